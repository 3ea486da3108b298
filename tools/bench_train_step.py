#!/usr/bin/env python
"""Time one CPU training step (forward + backward) of the CPU preset's Mask R-CNN variants.

Compares, in one process and interleaved (so machine noise hits every variant alike): the
float32 step against bfloat16 autocast (SOLVER.AMP.ENABLED on CPU), the preset's ResNet-18
up to res4 (riskmap/modeling/backbone.py) against the same network with res5 and detectron2's
ResNet-FPN, and the sparse ROIAlign (riskmap/modeling/roi_align.py, the preset's) against
torchvision's. Every variant runs at the preset's stage "all" (its input size and
RISKMAP.ALL_FREEZE_AT, read from --config-file; stage "heads", FREEZE_AT 5, is its first
epoch only) unless --size and --freeze-at say otherwise; --versus adds the preset's model at
another size and FREEZE_AT to the same rounds. Prints the median seconds per step, the ratio
against the float32 res5 model with torchvision's ROIAlign (detectron2's own model; > 1 =
faster) and each step as a multiple of the preset's. bfloat16 is timed only where the CPU has
it natively (emulated it is several times slower) unless --bf16 asks for it.

Examples:
    python tools/bench_train_step.py --threads 1 --repeat 8
    # the preset against its inputs before (128 px, every layer) and at 192 px, every layer
    python tools/bench_train_step.py --versus 171x128:0 --versus 256x192:0
"""

import argparse
import dataclasses
import statistics
import sys
import time

from riskmap.utils.cli import fail, number_problem, repo_path, run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import torch  # noqa: E402
from detectron2.data.transforms import ResizeShortestEdge  # noqa: E402
from detectron2.structures import BitMasks, Boxes, Instances  # noqa: E402
from detectron2.utils.events import EventStorage  # noqa: E402

from riskmap.config import ConfigError, load_config  # noqa: E402
from riskmap.engine.training import cpu_has_native_bf16  # noqa: E402
from riskmap.experiments.demo import DemoSettings  # noqa: E402
from riskmap.modeling import build_model  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402

CONFIG = "configs/cpu/safety_plain.yaml"  # of the repository, found from any folder
WITH_RES5 = ["MODEL.BACKBONE.NAME", "build_resnet_fpn_backbone",
             "MODEL.RESNETS.OUT_FEATURES", "['res2','res3','res4','res5']",
             "MODEL.FPN.IN_FEATURES", "['res2','res3','res4','res5']",
             "MODEL.ANCHOR_GENERATOR.SIZES", "[[16],[32],[64],[128],[256]]",
             "MODEL.RPN.IN_FEATURES", "['p2','p3','p4','p5','p6']",
             "MODEL.ROI_HEADS.IN_FEATURES", "['p2','p3','p4','p5']"]
TORCHVISION_ROI_ALIGN = ["RISKMAP.CPU_ROI_ALIGN", "torchvision"]
PRESET = "res4, float32, sparse ROIAlign (preset)"
BASELINE = "res5, float32"


def preset_input(cfg) -> tuple[int, int]:
    """(width, height) the config's INPUT makes of the demo's renders in training (the CPU
    preset: 256x192, the renders at their own size)."""
    fields = {f.name: f.default for f in dataclasses.fields(DemoSettings)}
    h, w = ResizeShortestEdge.get_output_shape(fields["height"], fields["width"],
                                               max(cfg.INPUT.MIN_SIZE_TRAIN),
                                               cfg.INPUT.MAX_SIZE_TRAIN)
    return w, h


def parse_size(text: str, option: str) -> tuple[int, int]:
    """WIDTHxHEIGHT in pixels."""
    try:
        w, h = (int(v) for v in text.split("x"))
    except ValueError:
        w = h = 0
    if w < 32 or h < 32:
        raise ValueError(f"{option} {text!r}: give WIDTHxHEIGHT of at least 32x32, e.g. 256x192")
    return w, h


def parse_versus(text: str) -> tuple[tuple[int, int], int]:
    """WIDTHxHEIGHT:FREEZE_AT of --versus."""
    size, _, freeze = text.partition(":")
    if not freeze.isdigit() or not 0 <= int(freeze) <= 5:
        raise ValueError(f"--versus {text!r}: give WIDTHxHEIGHT:FREEZE_AT with FREEZE_AT 0 to 5, "
                         "e.g. 171x128:0")
    return parse_size(size, "--versus"), int(freeze)


def build(config: str, opts: list[str], freeze_at: int):
    """The config's model with ``opts`` and MODEL.BACKBONE.FREEZE_AT ``freeze_at``, in training
    mode, random weights (the step's cost does not depend on them)."""
    cfg = load_config(config, ["MODEL.WEIGHTS", "", *opts])
    cfg.MODEL.BACKBONE.FREEZE_AT = freeze_at
    model = build_model(cfg)
    model.train()
    return model


def batch(n: int, h: int, w: int, objects: int, seed: int = 0) -> list[dict]:
    """``n`` random images with ``objects`` box-shaped instances each (classes 0..2)."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(n):
        xy = torch.rand(objects, 2, generator=g) * torch.tensor([w * 0.8, h * 0.8])
        wh = 8 + torch.rand(objects, 2, generator=g) * torch.tensor([w * 0.3, h * 0.3])
        boxes = torch.cat([xy, (xy + wh).minimum(torch.tensor([w - 1.0, h - 1.0]))], 1)
        masks = torch.zeros(objects, h, w, dtype=torch.bool)
        for i, (x0, y0, x1, y1) in enumerate(boxes.int().tolist()):
            masks[i, y0:y1 + 1, x0:x1 + 1] = True
        inst = Instances((h, w), gt_boxes=Boxes(boxes), gt_masks=BitMasks(masks),
                         gt_classes=torch.randint(0, 3, (objects,), generator=g))
        image = torch.randint(0, 256, (3, h, w), dtype=torch.uint8, generator=g)
        out.append({"image": image, "instances": inst})
    return out


def step(model, data, bf16: bool) -> float:
    """Wall seconds of one forward + backward pass."""
    t0 = time.perf_counter()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        loss = sum(model(data).values())
    loss.backward()
    model.zero_grad(set_to_none=True)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = parser(__doc__)
    p.add_argument("--config-file", default=CONFIG,
                   help="the preset's config; its INPUT and RISKMAP.ALL_FREEZE_AT set --size "
                   "and --freeze-at where they are not given")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--repeat", type=int, default=8, help="timed steps per variant")
    p.add_argument("--batch", type=int, default=4, help="images per step")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="WIDTHxHEIGHT of the input images (default: what the config's INPUT "
                   "makes of the demo's renders: 256x192 for configs/cpu/)")
    p.add_argument("--freeze-at", type=int, default=None, choices=range(6), metavar="0-5",
                   help="MODEL.BACKBONE.FREEZE_AT of every variant (default: the config's "
                   "RISKMAP.ALL_FREEZE_AT, stage \"all\": 3 for configs/cpu/)")
    p.add_argument("--versus", action="append", default=[], metavar="WxH:FREEZE_AT",
                   help="also time the preset's model at this size and FREEZE_AT (repeatable)")
    p.add_argument("--objects", type=int, default=16, help="instances per image")
    p.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=None,
                   help="time the bfloat16 variants (default: where the CPU has native bf16)")
    a = p.parse_args(argv)
    for bad in (number_problem("--threads", a.threads, low=1),
                number_problem("--repeat", a.repeat, low=1),
                number_problem("--batch", a.batch, low=1),
                number_problem("--objects", a.objects, low=1)):
        if bad:
            return fail(bad)
    a.config_file = repo_path(a.config_file)
    try:
        cfg = load_config(a.config_file, ["MODEL.WEIGHTS", ""])
        w, h = preset_input(cfg) if a.size is None else parse_size(a.size, "--size")
        versus = [parse_versus(v) for v in a.versus]
    except (ConfigError, ValueError) as e:
        return fail(str(e))
    freeze = cfg.RISKMAP.ALL_FREEZE_AT if a.freeze_at is None else a.freeze_at
    torch.set_num_threads(a.threads)
    tv = TORCHVISION_ROI_ALIGN
    # name: (opts, bf16, (width, height), FREEZE_AT)
    variants = {
        BASELINE: ([*WITH_RES5, *tv], False, (w, h), freeze),
        "res5, bfloat16": ([*WITH_RES5, *tv], True, (w, h), freeze),
        "res4, float32": (tv, False, (w, h), freeze),
        "res4, bfloat16": (tv, True, (w, h), freeze),
        PRESET: ([], False, (w, h), freeze),
    }
    for (vw, vh), f in versus:
        variants[f"preset at {vw}x{vh}, FREEZE_AT {f}"] = ([], False, (vw, vh), f)
    if not (cpu_has_native_bf16() if a.bf16 is None else a.bf16):
        variants = {k: v for k, v in variants.items() if not v[1]}
    data = {size: batch(a.batch, size[1], size[0], a.objects) for _, _, size, _ in
            variants.values()}
    models = {name: build(a.config_file, opts, f) for name, (opts, _, _, f) in variants.items()}
    times: dict[str, list[float]] = {name: [] for name in variants}
    with EventStorage():
        for name, (_, bf16, size, _) in variants.items():
            step(models[name], data[size], bf16)  # warm-up (oneDNN primitive caches)
        for _ in range(a.repeat):  # round-robin: every variant once per round
            for name, (_, bf16, size, _) in variants.items():
                times[name].append(step(models[name], data[size], bf16))
    base = statistics.median(times[BASELINE])
    preset = statistics.median(times[PRESET])
    print(f"{a.batch} images of {w}x{h}, FREEZE_AT {freeze} ({a.config_file}), {a.objects} "
          f"instances each, {a.threads} thread(s), median of {a.repeat} interleaved steps; "
          f"speed vs {BASELINE} (> 1: faster), step vs the preset's:")
    for name, t in times.items():
        params = sum(q.numel() for q in models[name].parameters()) / 1e6
        med = statistics.median(t)
        print(f"  {name:42s} {med:6.3f} s/step  {base / med:4.2f}x  {med / preset:4.2f}x preset"
              f"  ({params:.1f} M parameters)")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
