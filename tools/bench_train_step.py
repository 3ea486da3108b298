#!/usr/bin/env python
"""Time one CPU training step (forward + backward) of the CPU preset's Mask R-CNN variants.

Compares, in one process and interleaved (so machine noise hits every variant alike): the
float32 step against bfloat16 autocast (SOLVER.AMP.ENABLED on CPU), the preset's ResNet-18
up to res4 (riskmap/modeling/backbone.py) against the same network with res5 and detectron2's
ResNet-FPN, and the sparse ROIAlign (riskmap/modeling/roi_align.py, the preset's) against
torchvision's. Prints the median seconds per step and the ratios against the float32 res5
model with torchvision's ROIAlign (detectron2's own model). bfloat16 is timed only where the
CPU has it natively (emulated it is 8x slower) unless --bf16 asks for it.

Example:
    python tools/bench_train_step.py --threads 1 --repeat 8
"""

import argparse
import statistics
import sys
import time

from riskmap.utils.cli import run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import torch  # noqa: E402

CONFIG = "configs/cpu/safety_plain.yaml"
WITH_RES5 = ["MODEL.BACKBONE.NAME", "build_resnet_fpn_backbone",
             "MODEL.RESNETS.OUT_FEATURES", "['res2','res3','res4','res5']",
             "MODEL.FPN.IN_FEATURES", "['res2','res3','res4','res5']",
             "MODEL.ANCHOR_GENERATOR.SIZES", "[[16],[32],[64],[128],[256]]",
             "MODEL.RPN.IN_FEATURES", "['p2','p3','p4','p5','p6']",
             "MODEL.ROI_HEADS.IN_FEATURES", "['p2','p3','p4','p5']"]


TORCHVISION_ROI_ALIGN = ["RISKMAP.CPU_ROI_ALIGN", "torchvision"]


def build(opts: list[str]):
    from riskmap.config import load_config
    from riskmap.modeling import build_model

    cfg = load_config(CONFIG, ["MODEL.WEIGHTS", "", *opts])
    cfg.MODEL.BACKBONE.FREEZE_AT = 0
    model = build_model(cfg)
    model.train()
    return model


def batch(n: int, h: int, w: int, objects: int, seed: int = 0) -> list[dict]:
    """``n`` random images with ``objects`` box-shaped instances each (classes 0..2)."""
    from detectron2.structures import BitMasks, Boxes, Instances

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
    t0 = time.perf_counter()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        loss = sum(model(data).values())
    loss.backward()
    model.zero_grad(set_to_none=True)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--repeat", type=int, default=8, help="timed steps per variant")
    p.add_argument("--batch", type=int, default=4, help="images per step")
    p.add_argument("--size", default="171x128", help="WIDTHxHEIGHT of the input images")
    p.add_argument("--objects", type=int, default=16, help="instances per image")
    p.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=None,
                   help="time the bfloat16 variants (default: where the CPU has native bf16)")
    a = p.parse_args(argv)
    from detectron2.utils.events import EventStorage

    from riskmap.engine.training import cpu_has_native_bf16

    torch.set_num_threads(a.threads)
    w, h = (int(v) for v in a.size.split("x"))
    data = batch(a.batch, h, w, a.objects)
    tv = TORCHVISION_ROI_ALIGN
    variants = {
        "res5, float32": ([*WITH_RES5, *tv], False),
        "res5, bfloat16": ([*WITH_RES5, *tv], True),
        "res4, float32": (tv, False),
        "res4, bfloat16": (tv, True),
        "res4, float32, sparse ROIAlign (preset)": ([], False),
    }
    if not (cpu_has_native_bf16() if a.bf16 is None else a.bf16):
        variants = {k: v for k, v in variants.items() if not v[1]}
    models = {name: build(opts) for name, (opts, _) in variants.items()}
    times: dict[str, list[float]] = {name: [] for name in variants}
    with EventStorage():
        for name, (_, bf16) in variants.items():
            step(models[name], data, bf16)  # warm-up (oneDNN primitive caches)
        for _ in range(a.repeat):
            for name, (_, bf16) in variants.items():
                times[name].append(step(models[name], data, bf16))
    base = statistics.median(times["res5, float32"])
    print(f"{a.batch} images of {w}x{h}, {a.objects} instances each, {a.threads} thread(s), "
          f"median of {a.repeat} steps:")
    for name, t in times.items():
        params = sum(q.numel() for q in models[name].parameters()) / 1e6
        med = statistics.median(t)
        print(f"  {name:40s} {med:6.3f} s/step  {base / med:4.2f}x  ({params:.1f} M parameters)")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
