"""``make demo``: the whole pipeline at CPU scale, end to end, in one folder.

Phases (each timed; a rerun skips what is already done and resumes the rest):
render a small dataset with the built-in scene, build the COCO annotations of every grouping,
train the six runs with the CPU preset on this machine (submitit's local executor), write
Table 2 (LaTeX, Markdown, CSV), a gallery of the augmented runs on held-out renders and a
costmap figure of one held-out render. Everything goes to ``runs/demo/``.

The CPU demo trains tiny models from scratch for a few iterations: its numbers show that the
pipeline works, not the paper's results (those need GPUs and COCO weights:
``tools/sweep.py`` with the default preset).
"""

from __future__ import annotations

import json
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from PIL import Image

from riskmap import render
from riskmap.config import load_config
from riskmap.costmap.params import CostmapParams, load_params
from riskmap.costmap.pipeline.frame import (
    costmap_from_frame,
    detections_from_run,
    ground_truth_frame,
    pick_contrast_frame,
    read_image,
    save_costmaps,
    write_costmap_outputs,
)
from riskmap.data.coco_builder import build_coco, coco_image_root
from riskmap.data.sequence import read_sequence
from riskmap.engine.predictor import RunPredictor
from riskmap.engine.run_files import run_names
from riskmap.engine.training import cpu_kind
from riskmap.experiments import gallery, sweep
from riskmap.experiments.costmap_table import (
    CostmapTableError,
    Table3Scorer,
    drive_folders,
    sweep_passes,
    sweep_runs,
    write_table3,
)
from riskmap.experiments.curves import CurvesError, write_curves
from riskmap.experiments.drive_video import DriveVideo
from riskmap.experiments.navigation_table import (
    GROUND_TRUTH,
    NavigationScorer,
    NavigationTableError,
    write_table4,
)
from riskmap.experiments.operating_points import (
    OperatingPointError,
    choose_for_runs,
    val_images,
)
from riskmap.experiments.tables import write_tables
from riskmap.experiments.tables.summary import log_summary, precision, summary_enabled
from riskmap.render.settings import PEOPLE
from riskmap.utils.atomic import atomic_path, write_json, write_text

PRESET = "cpu"


def preset_dataset(preset: str = PRESET) -> str:
    """The dataset name a sweep preset trains on (``RISKMAP.DATASET`` of its configs)."""
    return load_config(str(sweep.preset_dir(preset) / f"{run_names()[0]}.yaml")).RISKMAP.DATASET


@dataclass
class DemoSettings:
    """Sizes of the demo; the defaults took 17 to 21 minutes on a 2-core CPU without native
    bfloat16, with the machine's speed of the hour (limit: 20; docs/cpu_recipe.md, section 14),
    and 12 min 45 s on one with it before the class-weighted loss (section 10)."""

    out: Path = Path("runs/demo")
    images: int = 288
    width: int = 256
    height: int = 192
    # 2 samples + OIDN with the FAST prefilter: 0.59 s per image against 1.39 s for 4 samples
    # with the ACCURATE one (the base weights' renders), alike to the eye (docs/cpu_recipe.md,
    # section 8).
    samples: int = 2
    denoise: bool = True
    denoise_prefilter: str = "FAST"
    images_per_layout: int = 8
    # People per layout of the built-in scene; 8-14 (tools/demo.py --people 8,14) lifted the
    # person class but lowered others in one run (docs/cpu_recipe.md, section 7).
    people: tuple[int, int] = PEOPLE
    # Counts: 192 train, 24 validation (the operating points are chosen there; no table uses
    # them) and 72 held-out test renders. The split's permutation is the same as 192,0,96's,
    # so the training renders and the runs are too; 24 of the old 96 test renders moved.
    split: str = "192,24,72"
    # "image" (as the paper's: held-out renders are other views of the training layouts) or
    # "layout" (held-out renders show layouts that no training render shows).
    split_by: str = "image"
    # Instances under 144 px at 256x192 (12x12 px; the CPU preset trains at the render size) are
    # dropped: most cartons on the racks are smaller than that (see docs/cpu_recipe.md).
    min_area: int = 144
    seed: int = 0
    gallery_images: int = 4
    score_thresh: float = 0.3
    sweep_opts: list[str] = field(default_factory=list)
    # One thread per run, two runs at a time on two cores: small models scale poorly over
    # threads, so this beats one run at a time with two threads.
    cpus_per_run: int | None = 1
    # A palette copy of the gallery for the README (maintainers: docs/demo_gallery.png, a
    # tracked file); None by default so that a user's run leaves the working tree clean.
    readme_png: Path | None = None
    # Sweep preset of the six runs (riskmap.experiments.sweep.PRESETS).
    preset: str = PRESET
    # Held-out evaluations during training, for the learning curves (TEST.EVAL_PERIOD,
    # counted over both stages; 0 = only the final one). Each costs one pass over the test set:
    # every 168 of the 336 iterations, two points per run.
    eval_period: int = 168
    # The costmap over time: one robot drive per scenario (riskmap.render.scenarios: people
    # placed relative to the robot's path), this many frames each at ``sequence_fps`` (render
    # seed ``seed``); Table 3's drive section, Table 4's drive problems and the videos use
    # them (0 = skipped).
    sequence_frames: int = 30
    sequence_fps: float = 5.0
    scenarios: tuple[str, ...] = ("crossing", "head_on", "standing", "narrow_aisle")
    # The drive whose videos and strips the demo writes (its index in ``scenarios``).
    video_scenario: int = 0
    # Marking and clearing ranges of the drives' fused maps (m). Nav2's defaults, 2.5 and 3.0,
    # keep only what is within 2.5 m: a person 3 m ahead would mark nothing. The demo writes
    # them into <out>/costmap.yaml, which the README's commands pass as --params.
    sequence_ranges: tuple[float, float] = (8.0, 10.0)
    # A palette copy of the video's frame strip for the README (docs/demo_costmap_strip.png);
    # the costmap, operating-point and navigation figures go beside it.
    readme_strip: Path | None = None


# ``tools/demo.py --preset NAME``: the demo (17-21 minutes) and the CPU-scale experiment
# (configs/cpu_long/: 1056 renders, 1 h 14 min on 2 cores with native bf16; limit 2 hours).
DEMO_PRESETS = {
    "cpu": DemoSettings(),
    # 2592 iterations a run: a held-out evaluation every 2 epochs (432) keeps the curves at
    # 6 points, so evaluation costs a few minutes of the 2 hours rather than half an hour.
    # Renders as the demo does (2 samples, FAST prefilter): about 12 minutes instead of 26.
    "cpu-long": DemoSettings(out=Path("runs/cpu_long"), images=1056, split="864,0,192",
                             preset="cpu-long", eval_period=432),
}


class Phases:
    """Prints a banner per phase and its wall time; keeps the times for the summary."""

    def __init__(self, stream=sys.stdout):
        self.times: dict[str, float] = {}
        self.stream = stream
        self.start = time.monotonic()

    @contextmanager
    def phase(self, name: str):
        print(f"\n=== {name} ===", file=self.stream, flush=True)
        t0 = time.monotonic()
        yield
        self.times[name] = time.monotonic() - t0
        print(f"=== {name}: {self.times[name]:.0f} s (total {self.total:.0f} s) ===",
              file=self.stream, flush=True)

    @property
    def total(self) -> float:
        return time.monotonic() - self.start


def _done_marker(folder: Path) -> Path:
    return folder / ".demo_done.json"


def render_phase(s: DemoSettings, raw: Path) -> Path:
    """Renders ``s.images`` images of the built-in scene into ``raw`` (skipped when done)."""
    marker = _done_marker(raw)
    if marker.is_file():
        print(f"renders already in {raw}, skipped")
        return raw

    # Few samples + denoising: clean enough and a few seconds per image on 2 cores.
    render.render_dataset(raw, num_images=s.images, resolution=(s.width, s.height),
                          samples=s.samples, denoise=s.denoise,
                          denoise_prefilter=s.denoise_prefilter, seed=s.seed,
                          images_per_layout=s.images_per_layout, people=s.people)
    write_json(marker, {"images": s.images, "width": s.width, "height": s.height,
                        "samples": s.samples, "people": list(s.people)})
    return raw


def build_phase(s: DemoSettings, raw: Path, datasets: Path) -> Path:
    """COCO annotations of every grouping in ``datasets/<preset dataset>/`` (skipped when done)."""
    target = datasets / preset_dataset(s.preset)
    marker = _done_marker(target)
    if marker.is_file():
        print(f"annotations already in {target}/annotations, skipped")
        return target

    summary = build_coco(raw, target, split=s.split, seed=s.seed, min_area=s.min_area,
                         split_by=s.split_by)
    write_json(marker, {"split": s.split, "split_by": s.split_by, "min_area": s.min_area})
    print(f"images per split: {summary['images']}; annotations in {target / 'annotations'}")
    return target


def sweep_phase(s: DemoSettings, datasets: Path):
    """The six CPU runs on the local executor; returns the planned sweep."""
    # The jobs inherit this environment; the demo's data never touches ./datasets.
    os.environ["DETECTRON2_DATASETS"] = str(datasets.absolute())
    opts = [*(["TEST.EVAL_PERIOD", str(s.eval_period)] if s.eval_period else []), *s.sweep_opts]
    plan = sweep.plan_sweep(s.out.name, s.out.parent, s.preset, opts=opts,
                            gpus_per_run=0, cpus_per_run=s.cpus_per_run)
    # Table 2 differs between the two (docs/reports.md): say which this machine trains in.
    print(f"sweep: the runs train in {cpu_kind(s.sweep_opts)} on this CPU")
    res = sweep.Resources(gpus_per_run=0, cpus_per_run=s.cpus_per_run, timeout_min=120)
    # The summary (tables, curves, wandb summary run) comes at the demo's end (summary_phase).
    sweep.submit_sweep(plan, "local", res, summary=False)
    print(sweep.format_status(sweep.sweep_status(plan.folder)))
    return plan


# The recorded Table 2 of ``make demo``'s default settings, per precision of its runs
# (docs/, beside the README that quotes it): only a float32 run has been recorded.
REFERENCE_DIR = Path(__file__).resolve().parents[2] / "docs"
TABLE2_REFERENCES = {"fp32": "demo_table2.csv"}


def compare_table2(frame: pd.DataFrame, kind: str, reference_dir: Path = REFERENCE_DIR
                   ) -> list[str]:
    """Lines comparing Table 2's averages (``frame``: :func:`write_tables`' DataFrame) with the
    recorded run of the same precision (``kind``: :func:`cpu_kind`'s), or saying none is."""
    prec = precision(kind)
    name = TABLE2_REFERENCES.get(prec)
    path = reference_dir / name if name else None
    if path is None or not path.is_file():
        known = ", ".join(f"{k} ({v})" for k, v in TABLE2_REFERENCES.items())
        return [f"table: no {prec} reference recorded (the runs trained in {kind}); the "
                f"recorded ones: {known}: their numbers are not this precision's"]
    ref = pd.read_csv(path)
    out = [f"table: the runs trained in {kind} ({prec}); average AP50 against the {prec} "
           f"reference {path.name} (this run - reference):"]
    for grouping in dict.fromkeys(frame["grouping"]):
        mine = frame[(frame["grouping"] == grouping) & (frame["section"] == "average")]
        theirs = ref[(ref["grouping"] == grouping) & (ref["section"] == "average")]
        if mine.empty or theirs.empty:
            continue
        parts = []
        for variant in ("plain", "aug"):
            a = pd.to_numeric(mine[variant], errors="coerce").iloc[0]
            b = pd.to_numeric(theirs[variant], errors="coerce").iloc[0]
            parts.append(f"{variant} {a:.1f} (reference {b:.1f}, {a - b:+.1f})"
                         if pd.notna(a) and pd.notna(b) else f"{variant} -")
        out.append(f"  {grouping}: " + ", ".join(parts))
    return out


def table_phase(s: DemoSettings) -> dict:
    """Table 2 of boxes (the paper's) and, beside it, of masks (``table2_mask.*``); the
    precision the runs trained in and Table 2 against the reference of that precision."""
    out = write_tables(s.out, s.out / "table2.tex")
    for run, why in out["problems"].items():
        print(f"table: {run}: {why}", file=sys.stderr)
    print(out["markdown"])
    print("\n".join(compare_table2(out["frame"], cpu_kind(s.sweep_opts))))
    masks = write_tables(s.out, s.out / "table2_mask.tex", task="segm")
    out.update(mask_tex=masks["tex"], mask_md=masks["md"], mask_csv=masks["csv"],
               mask_frame=masks["frame"])
    return out


def summary_phase(s: DemoSettings, tables: dict, curves: Path | None,
                  frames: dict | None = None, outputs: dict | None = None) -> str | None:
    """The sweep's wandb summary run (Table 2 of boxes and masks, the curves; Tables 3 and 4,
    the gallery, the costmap and navigation figures and the drive video when there), in the
    runs' ``wandb/`` tree: how every sweep ends."""
    if not summary_enabled(s.out):
        print("wandb: the runs do not log to wandb (RISKMAP.WANDB), no summary run")
        return None
    outputs = outputs or {}
    media = {key: outputs[name] for key, name in (
        ("gallery", "gallery"), ("costmap_figure", f"costmap_{COSTMAP_RUN}_figure"),
        ("navigation_example", "table4_example"),
        ("operating_points", "operating_points_figure"),
        ("drive_video", f"costmap_drive_{COSTMAP_RUN}_video")) if name in outputs}
    kind = cpu_kind(s.sweep_opts)
    config = {"preset": s.preset, "images": s.images, "split": s.split, "seed": s.seed,
              "resolution": f"{s.width}x{s.height}", "scenarios": list(s.scenarios),
              "training": kind, "cpu_kind": kind, "precision": precision(kind)}
    line = log_summary(s.out, {"table2": tables["frame"], "table2_mask": tables["mask_frame"]},
                       {"png": curves, "csv": curves.with_suffix(".csv")} if curves else None,
                       results=frames or {}, media=media, config=config)
    print(f"{line}; upload everything: wandb sync {s.out}/wandb/offline-run-*")
    return line


def held_out_images(dataset_dir: Path, grouping: str = "safety", limit: int | None = None
                    ) -> list[Path]:
    """Image files of the test split (never trained on), in annotation order."""
    json_file = dataset_dir / "annotations" / f"{grouping}_test.json"
    root = coco_image_root(json_file)
    files = [root / img["file_name"] for img in json.loads(json_file.read_text())["images"]]
    return files[:limit] if limit else files


def render_gallery_phase(s: DemoSettings, raw: Path) -> Path:
    """The first renders with their ground truth by safety class (the paper's Fig. 5)."""
    out = s.out / "gallery" / "renders.png"
    gallery.make_render_gallery(raw, out, max_images=s.gallery_images, cell_width=256)
    return out


def gallery_phase(s: DemoSettings, dataset_dir: Path, plan) -> Path | None:
    """The augmented runs' predictions on held-out renders (the paper's Fig. 1)."""
    runs = [Path(r.output_dir) for r in plan.runs if r.name.endswith("_aug") and r.finished]
    if not runs:
        print("gallery: no finished augmented run, skipped", file=sys.stderr)
        return None
    out = s.out / "gallery" / "gallery.png"
    # Tiny CPU models are unsure of themselves: a lower threshold still shows what they see.
    gallery.make_gallery(held_out_images(dataset_dir, limit=s.gallery_images), runs, out,
                 score_thresh=s.score_thresh, cell_width=240, input_column=True)
    if s.readme_png is not None:
        write_small_png(out, s.readme_png)
    return out


def write_small_png(src: Path, dst: Path, colours: int = 256) -> None:
    """A palette copy of ``src`` (a few hundred kB instead of about 1 MB) for the README."""
    with Image.open(src) as im, atomic_path(dst) as tmp:
        im.convert("RGB").quantize(colours, method=Image.Quantize.FASTOCTREE).save(
            tmp, format="PNG", optimize=True)


# The run whose costmaps the demo draws beside the ground truth's (the product a robot runs).
COSTMAP_RUN = "safety_plain"


def _costmap_run(s: DemoSettings) -> Path | None:
    run = s.out / COSTMAP_RUN
    if not (run / "results.json").is_file():
        print(f"costmap: {COSTMAP_RUN} did not finish: drawing the ground truth only",
              file=sys.stderr)
        return None
    return run


def costmap_params_file(s: DemoSettings) -> Path:
    """``<out>/costmap.yaml``: the demo's costmap parameters (the drives' ranges), which the
    demo uses and the README's commands pass as ``--params``."""
    obstacle_range, raytrace_range = s.sequence_ranges
    path = s.out / "costmap.yaml"
    write_text(path, "# make demo's costmap parameters (tools/costmap.py, eval_costmap.py, "
               "eval_navigation.py --params)\n"
               f"obstacle_max_range: {obstacle_range:g}\nraytrace_max_range: "
               f"{raytrace_range:g}\n")
    return path


def costmap_phase(s: DemoSettings, dataset_dir: Path, raw: Path, params: CostmapParams
                  ) -> dict:
    """Classic vs semantic costmap of a held-out render in which static, dynamic and human
    obstacles all lie inside the map (the first one if none does), from its ground truth and
    from the safety run's detections at its operating points (``<stem>_safety_plain_*``)."""
    layouts = {p.name: p.parent.parent for p in raw.glob("layout_*/images/*.png")}
    frames = [(layouts[img.name], img.stem) for img in held_out_images(dataset_dir)]
    choice = pick_contrast_frame(frames)
    if choice is None:
        print("costmap: no held-out render has static, dynamic and human obstacles inside the "
              "map; drawing the first one", file=sys.stderr)
        raw_dir, stem = frames[0]
    else:
        raw_dir, stem = choice.raw_dir, choice.stem
        counts = ", ".join(f"{n} {c}" for c, n in choice.counts.items())
        print(f"costmap: held-out render {stem} ({counts} inside the map)")
    out = write_costmap_outputs(raw_dir, stem, s.out / "costmap", params=params)
    run = _costmap_run(s)
    if run is not None:
        predictor = RunPredictor.for_costmap(run)
        camera, depth, _ = ground_truth_frame(raw_dir, stem)
        dets = detections_from_run(predictor, read_image(Path(raw_dir) / "images" /
                                                         f"{stem}.png"))
        result = costmap_from_frame(dets, depth, camera, params=params)
        # its classic map is the ground truth's (depth only): written once, above
        paths = save_costmaps(result, s.out / "costmap", f"{stem}_{COSTMAP_RUN}",
                              title=f"frame {stem}: {COSTMAP_RUN} "
                                    f"({predictor.operating_points.describe()})",
                              kinds=("semantic",))
        out.update({f"{COSTMAP_RUN}_{k}": v for k, v in paths.items()})
    if s.readme_strip is not None:  # maintainers: the README's costmap figures
        docs = s.readme_strip.parent
        write_small_png(out["figure"], docs / "demo_costmap_truth.png")
        if f"{COSTMAP_RUN}_figure" in out:
            write_small_png(out[f"{COSTMAP_RUN}_figure"], docs / "demo_costmap.png")
    return out


def operating_points_phase(s: DemoSettings, datasets: Path, plan) -> dict:
    """Each finished run's score thresholds per safety class, chosen on the validation split
    (``<run>/operating_points.json``), and the safety runs' coverage / over-cost figures."""
    runs = {r.name: Path(r.output_dir) for r in plan.runs if r.finished}
    if not runs:
        print("operating points: no finished run, skipped", file=sys.stderr)
        return {}
    try:
        images = val_images(preset_dataset(s.preset), datasets)
    except OperatingPointError as e:
        print(f"operating points: {e}; the runs keep a score of 0.5", file=sys.stderr)
        return {}
    out = choose_for_runs(runs, images, figure_runs=[COSTMAP_RUN])
    for name, res in out.items():
        th = ", ".join(f"{c} >= {t:g}" for c, t in res["thresholds"].items())
        print(f"operating points: {name}: {th} ({len(images)} validation images)")
    fig = runs.get(COSTMAP_RUN, Path()) / "operating_points.png"
    if not fig.is_file():
        return {}
    if s.readme_strip is not None:  # maintainers: the manual's figure
        write_small_png(fig, s.readme_strip.with_name("demo_operating_points.png"))
    return {"operating_points_figure": fig}


def scenarios_phase(s: DemoSettings) -> Path:
    """One robot drive per scenario (``s.scenarios``), ``s.sequence_frames`` frames each,
    into ``<out>/scenarios/layout_NNNN`` (skipped when done)."""
    raw = s.out / "scenarios"
    marker = _done_marker(raw)
    if not marker.is_file():
        render.render_dataset(raw, num_images=s.sequence_frames * len(s.scenarios),
                              resolution=(s.width, s.height), samples=s.samples,
                              denoise=s.denoise, denoise_prefilter=s.denoise_prefilter,
                              seed=s.seed, sequence=True, fps=s.sequence_fps,
                              scenarios=tuple(s.scenarios))
        write_json(marker, {"frames": s.sequence_frames, "fps": s.sequence_fps,
                            "scenarios": list(s.scenarios)})
    return raw


# The score of a detection without operating points (the costmap tool's default).
TABLE3_SCORE = 0.5


def evaluation_phase(s: DemoSettings, datasets: Path, params: CostmapParams,
                     drives: Path | None) -> dict:
    """Table 3 (costmaps against their ground truth) and Table 4 (paths planned on them, scored
    on the ground truth) in one pass over the held-out renders and the scenario drives (the
    safety run detecting on them), with the drive video and strip of one scenario from the
    ground truth and from the safety run, the paths planned on them drawn."""
    runs = sweep_runs(s.out) if any((s.out / n / "results.json").is_file()
                                    for n in run_names()) else {}
    if not runs:
        print("tables 3 and 4: no finished run, skipped", file=sys.stderr)
        return {}
    drive_runs = [COSTMAP_RUN] if COSTMAP_RUN in runs else [next(iter(runs))]
    table3 = Table3Scorer(params)
    navigation = NavigationScorer(figure_run=drive_runs[0])
    scorers: list = [table3, navigation]
    videos = []
    if drives is not None:
        folders = drive_folders(drives)
        drive = folders[min(s.video_scenario, len(folders) - 1)]
        name = drive.name
        scenario = read_sequence(drive).scenario or name
        # the ground truth's strip (the README's), the safety run's video and strip
        for semantic, tag in ((GROUND_TRUTH, "truth"), (drive_runs[0], drive_runs[0])):
            video = s.out / "costmap" / f"drive_{tag}.mp4" if tag != "truth" else None
            videos.append((tag, DriveVideo(
                drive, semantic, video,
                s.out / "costmap" / f"drive_{tag}_strip.png", planner=navigation,
                params=params, fps=s.sequence_fps,
                title=f"{scenario} drive "
                      f"({'ground truth' if semantic == GROUND_TRUTH else semantic})")))
        scorers += [v for _, v in videos]
    try:
        sweep_passes(s.out, scorers, params=params, datasets=datasets, drive=drives,
                     drive_runs=drive_runs)
    except (CostmapTableError, NavigationTableError) as e:
        for _, v in videos:
            v.abort()
        print(f"tables 3 and 4: {e}", file=sys.stderr)
        return {}
    out: dict = {}
    for tag, v in videos:
        media = v.close()
        out.update({f"costmap_drive_{tag}_{kind}": path for kind, path in media.items()})
        if s.readme_strip is not None:
            write_small_png(media["strip"], s.readme_strip.with_name(
                s.readme_strip.stem + ("" if tag == "truth" else f"_{tag}") + ".png"))
    df3 = table3.frame()
    t3 = write_table3(df3, s.out / "table3.tex")
    print(t3["md"].read_text())
    df4 = navigation.frame()
    t4 = write_table4(df4, pd.DataFrame(navigation.records), s.out / "table4.tex")
    print(t4["md"].read_text())
    example = navigation.write_example(s.out / "table4_example.png")
    out.update(table3_tex=t3["tex"], table3_md=t3["md"], table3_csv=t3["csv"],
               table4_tex=t4["tex"], table4_md=t4["md"], table4_csv=t4["csv"],
               table4_problems=t4["problems"], frames={"table3": df3, "table4": df4})
    if example is not None:
        out["table4_example"] = example
        if s.readme_strip is not None:  # maintainers: the README's navigation figure
            write_small_png(example, s.readme_strip.with_name("demo_navigation.png"))
    return out


def curves_phase(s: DemoSettings) -> Path | None:
    """Loss and held-out AP50 against iteration of the six runs (``<out>/curves.png``)."""
    try:
        return write_curves(s.out, threads_per_run=s.cpus_per_run or 1)["png"]
    except CurvesError as e:
        print(f"curves: {e}", file=sys.stderr)
        return None


def run_demo(s: DemoSettings | None = None) -> dict:
    """Runs every phase; returns ``{"outputs": {what: path}, "times": {phase: s}}``."""
    s = s or DemoSettings()
    s.out.mkdir(parents=True, exist_ok=True)
    phases = Phases()
    raw, datasets = s.out / "raw", s.out / "datasets"
    outputs: dict[str, Path | str] = {}
    with phases.phase(f"1/7 render {s.images} images ({s.width}x{s.height})"):
        outputs["renders"] = render_phase(s, raw)
    with phases.phase("2/7 build COCO annotations (every grouping)"):
        dataset_dir = build_phase(s, raw, datasets)
        outputs["annotations"] = dataset_dir / "annotations"
    with phases.phase("3/7 sweep: six CPU runs (local executor)"):
        plan = sweep_phase(s, datasets)
        outputs["runs"] = plan.folder
    with phases.phase("4/7 Table 2 of boxes and of masks (tex, md, csv), learning curves"):
        tables = table_phase(s)
        curves = curves_phase(s)
        if curves:
            outputs["curves"] = curves
        outputs.update(table_tex=tables["tex"], table_md=tables["md"], table_csv=tables["csv"],
                       table_mask_md=tables["mask_md"])
    with phases.phase("5/7 galleries: renders, predictions on held-out renders"):
        outputs["render_gallery"] = render_gallery_phase(s, raw)
        gallery = gallery_phase(s, dataset_dir, plan)
        if gallery:
            outputs["gallery"] = gallery
            outputs["gallery_html"] = gallery.with_suffix(".html")
    with phases.phase("6/7 operating points: score thresholds chosen on the validation split"):
        outputs.update(operating_points_phase(s, datasets, plan))
    results: dict = {}
    with phases.phase("7/7 costmap figure, scenario drives, Tables 3 and 4, drive videos"):
        params_file = costmap_params_file(s)
        outputs["costmap_params"] = params_file
        params = load_params(params_file)
        outputs.update({f"costmap_{k}": v for k, v in
                        costmap_phase(s, dataset_dir, raw, params).items()})
        drives = scenarios_phase(s) if s.sequence_frames else None
        if drives is not None:
            outputs["scenario_drives"] = drives
        results = evaluation_phase(s, datasets, params, drives)
        outputs.update({k: v for k, v in results.items() if k != "frames"})
    with phases.phase("wandb summary run of the sweep (Tables 2, 3 and 4, curves, figures)"):
        if summary_phase(s, tables, curves, results.get("frames", {}), outputs):
            outputs["wandb"] = s.out / "wandb"
    unfinished = [r.name for r in plan.runs if not r.finished]
    summary = {"outputs": {k: str(v) for k, v in outputs.items()}, "times": phases.times,
               "total_s": phases.total, "unfinished_runs": unfinished}
    write_json(s.out / "demo_summary.json", summary, indent=1)
    print("\n=== demo finished ===")
    for name, sec in phases.times.items():
        print(f"  {sec:6.0f} s  {name}")
    print(f"  {phases.total:6.0f} s  total")
    print("outputs:")
    for key, value in outputs.items():
        print(f"  {key:14s} {value}")
    print("CPU demo numbers come from tiny models trained for minutes: they are not the paper's.")
    if unfinished:
        print(f"error: runs that did not finish: {', '.join(unfinished)} (logs: "
              f"python tools/sweep.py --runs-dir {s.out.parent} --name {s.out.name} --status); "
              "rerun the demo to resume them", file=sys.stderr)
    return summary
