"""Table 2 from run results: fed the paper's per-class numbers, it prints the paper's table."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from inprocess import REPO, run_python, run_tool
from tiny_runs import coco_doc, offline_runs, read_wandb_records, write_coco

from riskmap.classes import load_class_table
from riskmap.engine.evaluation import lookup_mean
from riskmap.experiments.tables import DASH, Bootstrap, write_tables

FIXTURE = REPO / "tests" / "data" / "paper_table2.json"
TOOL = "tools/make_tables.py"
RUNS = [f"{g}_{v}" for g in ("individual", "type", "safety") for v in ("plain", "aug")]


@pytest.fixture(scope="module")
def paper():
    return json.loads(FIXTURE.read_text())


def write_sweep(root: Path, paper: dict, skip=()) -> Path:
    sweep = root / "paper_sweep"
    for name, results in paper["runs"].items():
        if name in skip:
            continue
        results = json.loads(json.dumps(results))
        if results["grouping"] != "safety":
            # What training writes into results.json: the paper's mean of member classes.
            results["lookup_mean"] = lookup_mean(results["bbox"]["per_class_AP50"],
                                                 results["grouping"])
        (sweep / name).mkdir(parents=True, exist_ok=True)
        (sweep / name / "results.json").write_text(json.dumps(results))
    return sweep


def pdflatex(tex: Path) -> Path:
    exe = shutil.which("pdflatex")
    assert exe, "pdflatex missing: run tools/install_system_deps.sh"
    proc = subprocess.run([exe, "-interaction=nonstopmode", "-halt-on-error", tex.name],
                          cwd=tex.parent, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:]
    pdf = tex.with_suffix(".pdf")
    assert pdf.is_file() and pdf.stat().st_size > 1000
    return pdf


def check_paper_ready(tex: Path, pdf: Path) -> None:
    """A Table 2 with intervals as a paper prints it: one short caption sentence, the note as
    a paragraph under the table, intervals at full \\scriptsize (the table fits the line, no
    \\resizebox shrinks it) on one page; and the same as a fragment in a two-column paper."""
    text = tex.read_text()
    caption = [ln for ln in text.splitlines() if ln.startswith(r"\caption{")]
    # with lookup rows two floats (class rows, lookup rows), each a short caption
    assert len(caption) in (1, 2), caption
    assert all(len(c) < 100 and ". " not in c for c in caption), caption
    assert r"\end{tabular}}" in text, "the note is not a paragraph after the tabular"
    note = text.split(r"\end{tabular}}", 1)[1]
    assert "pycocotools" in note and "bootstrap interval" in note
    assert "$-$-" not in text
    log = pdf.with_suffix(".log").read_text()
    assert "riskmap table2:" in log and "scaled to" not in log, log[-2000:]
    assert "Float too large" not in log and "Overfull" not in log, log[-2000:]
    fragment = tex.with_name("fragment.tex")
    fragment.write_text(to_latex_fragment(text))
    paper = tex.with_name("paper.tex")
    paper.write_text("\\documentclass[twocolumn]{article}\n\\usepackage{booktabs}\n"
                     "\\usepackage{graphicx}\n\\usepackage[a4paper,margin=2cm]{geometry}\n"
                     "\\begin{document}\n\\input{fragment.tex}\nText.\n\\end{document}\n")
    log = pdflatex(paper).with_suffix(".log").read_text()
    assert "riskmap table2:" in log and "scaled to" not in log, log[-2000:]


def to_latex_fragment(document: str) -> str:
    """The table environment of a standalone table2.tex (what --fragment writes)."""
    return document.split("\\begin{document}\n", 1)[1].split("\\end{document}", 1)[0]


def read_csv(path: Path) -> pd.DataFrame:
    return pd.read_csv(path, na_values=[DASH], keep_default_na=False)


def value(frame, grouping, section, cls, variant):
    row = frame[(frame.grouping == grouping) & (frame.section == section) & (frame["class"] == cls)]
    assert len(row) == 1, (grouping, section, cls)
    return float(row[variant].iloc[0])


def test_paper_numbers_give_the_papers_table(tmp_path, paper):
    sweep = write_sweep(tmp_path, paper)
    out = tmp_path / "out" / "table2.tex"
    proc = run_tool(TOOL, sweep, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "run folder missing" not in proc.stderr and "unfinished" not in proc.stderr
    csv = read_csv(out.with_suffix(".csv"))
    md = out.with_suffix(".md").read_text()
    tex = out.read_text()
    assert proc.stdout.strip().startswith(md.strip().splitlines()[0])
    table = load_class_table()
    for name, results in paper["runs"].items():
        grouping, variant = results["grouping"], name.rsplit("_", 1)[1]
        per_class = results["bbox"]["per_class_AP50"]
        assert set(per_class) == set(table.grouping(grouping).classes)
        for cls, ap in per_class.items():
            assert value(csv, grouping, "class", cls, variant) == pytest.approx(ap, abs=1e-9)
            assert f"| {cls} |" in md and f"{ap:.2f}" in md and f"{ap:.2f}" in tex
        mean = sum(per_class.values()) / len(per_class)
        avg = value(csv, grouping, "average", "average", variant)
        assert avg == pytest.approx(mean, abs=5e-3)
        assert f"**{avg:.2f}**" in md and rf"\textbf{{{avg:.2f}}}" in tex
        for s, ap in paper["paper_lookup"].get(name, {}).items():
            got = value(csv, grouping, "lookup", s, variant)
            assert got == pytest.approx(ap, abs=1e-9), (name, s, got, ap)
            assert f"| {s} |" in md and f"{ap:.2f}" in md and f"{ap:.2f}" in tex
    # The paper's printed lookup rows, as in the brief's Table 1 check.
    assert value(csv, "individual", "lookup", "static", "plain") == pytest.approx(66.06, abs=5e-3)
    assert value(csv, "individual", "lookup", "dynamic", "plain") == pytest.approx(73.92, abs=5e-3)
    assert value(csv, "individual", "lookup", "human", "plain") == pytest.approx(82.84, abs=5e-3)
    assert value(csv, "type", "lookup", "static", "plain") == pytest.approx(67.67, abs=5e-3)
    assert value(csv, "type", "lookup", "dynamic", "plain") == pytest.approx(74.98, abs=5e-3)
    # The safety grouping has no lookup rows; the remapped rows (ours) have no paper values.
    assert csv[(csv.grouping == "safety") & csv.section.str.startswith("lookup")].empty
    remapped = csv[csv.section == "lookup_remapped"]
    assert len(remapped) == 2 * 3 and remapped[["plain", "aug"]].isna().all().all()
    assert "remapped evaluation (ours)" in md and "remapped evaluation (ours)" in tex
    assert "pycocotools" in md and "pycocotools" in tex
    pdflatex(out)


def test_rows_alphabetical_within_each_grouping(tmp_path, paper):
    out = tmp_path / "t.tex"
    assert run_tool(TOOL, write_sweep(tmp_path, paper), "--out", out, "--quiet").returncode == 0
    csv = read_csv(out.with_suffix(".csv"))
    table = load_class_table()
    assert list(dict.fromkeys(csv.grouping)) == list(table.names)
    for g in table.names:
        rows = csv[csv.grouping == g]
        assert list(rows[rows.section == "class"]["class"]) == sorted(table.grouping(g).classes)
        for sec in ("lookup", "lookup_remapped"):
            got = list(rows[rows.section == sec]["class"])
            assert got in ([], sorted(table.grouping("safety").classes))


def test_partial_sweep_shows_dashes_and_names_runs(tmp_path, paper):
    sweep = write_sweep(tmp_path, paper, skip=("type_aug",))
    (sweep / "individual_aug" / "results.json").unlink()  # unfinished run
    (sweep / "safety_plain" / "results.json").write_text("{not json")
    shutil.rmtree(sweep / "safety_aug")
    out = tmp_path / "partial" / "table2.tex"
    proc = run_tool(TOOL, sweep, "--out", out)
    assert proc.returncode == 0, proc.stderr
    for run in ("individual_aug", "type_aug", "safety_plain", "safety_aug"):
        assert run in proc.stderr, run
    for run in ("individual_plain", "type_plain"):
        assert f"{DASH} {run}:" not in proc.stderr
    csv = read_csv(out.with_suffix(".csv"))
    for g, v in (("individual", "aug"), ("type", "aug"), ("safety", "plain"), ("safety", "aug")):
        assert csv[csv.grouping == g][v].isna().all(), (g, v)
    assert value(csv, "individual", "class", "carton", "plain") == 81.76
    raw = out.with_suffix(".csv").read_text()
    assert f"individual,class,carton,81.76,{DASH}" in raw
    md = out.with_suffix(".md").read_text()
    assert f"| carton | 81.76 | {DASH} | door | 82.80 | {DASH} | dynamic | {DASH} | {DASH} |" in md
    pdflatex(out)


def test_empty_and_missing_sweep(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    # a folder that is no sweep at all is refused (tests/test_bad_input.py); a planned sweep
    # with no run finished yet gives the all-dash table
    (empty / "sweep.json").write_text("{}")
    proc = run_tool(TOOL, empty, "--fragment")
    assert proc.returncode == 0, proc.stderr
    assert all(r in proc.stderr for r in RUNS)
    frame = read_csv(empty / "table2.csv")
    assert frame[["plain", "aug"]].isna().all().all()
    frag = (empty / "table2.tex").read_text()
    assert r"\documentclass" not in frag and r"\toprule" in frag
    doc = empty / "doc.tex"
    doc.write_text("\\documentclass{article}\n\\usepackage{booktabs}\n\\begin{document}\n"
                   "\\input{table2.tex}\n\\end{document}\n")
    pdflatex(doc)

    proc = run_tool(TOOL, tmp_path / "nope", "--out", tmp_path / "x.tex")
    assert proc.returncode == 2 and "nope" in proc.stderr
    assert not (tmp_path / "x.tex").exists() and not (tmp_path / "x.md").exists()


def test_values_missing_inside_a_finished_run(tmp_path, paper):
    sweep = write_sweep(tmp_path, paper)
    path = sweep / "type_plain" / "results.json"
    results = json.loads(path.read_text())
    results["bbox"]["per_class_AP50"]["tools"] = None  # NaN: no test instances
    del results["lookup_mean"]
    path.write_text(json.dumps(results))
    proc = run_tool(TOOL, sweep, "--quiet")
    assert proc.returncode == 0
    assert "type_plain: no AP50 (no test objects?) for tools" in proc.stderr
    assert "type_plain: results.json has no lookup_mean" in proc.stderr
    csv = read_csv(sweep / "table2.csv")
    assert math.isnan(value(csv, "type", "class", "tools", "plain"))
    rest = [v for c, v in paper["runs"]["type_plain"]["bbox"]["per_class_AP50"].items()
            if c != "tools"]
    assert value(csv, "type", "average", "average", "plain") == pytest.approx(
        sum(rest) / len(rest), abs=5e-3)


# -- intervals, differences, seeds, bad input, wandb ---------------------------------------------
N_IMAGES = 12
USED = ["human", "rack", "shelf", "door", "trolley", "carton", "scooter"]


def _scene(rng) -> list:
    """Objects (image, individual class, box) of N_IMAGES 60x40 test images."""
    objects = []
    for img in range(1, N_IMAGES + 1):
        for _ in range(rng.integers(2, 5)):
            x0, y0 = int(rng.integers(0, 40)), int(rng.integers(0, 22))
            objects.append((img, USED[rng.integers(0, len(USED))],
                            (x0, y0, x0 + int(rng.integers(8, 20)), y0 + int(rng.integers(8, 18)))))
    return objects


def _predict(gt_doc, rng) -> list:
    """Contiguous-id COCO results: most objects found (jittered), some missed, false alarms."""
    n_cls = len(gt_doc["categories"])
    out = []
    for a in gt_doc["annotations"]:
        if rng.random() < 0.2:
            continue
        x, y, w, h = a["bbox"]
        cat = a["category_id"] - 1 if rng.random() < 0.85 else int(rng.integers(0, n_cls))
        out.append({"image_id": a["image_id"], "category_id": cat, "score": float(rng.random()),
                    "bbox": [x + float(rng.normal(0, 1.5)), y + float(rng.normal(0, 1.5)), w, h]})
    for img in range(1, N_IMAGES + 1):
        out.append({"image_id": img, "category_id": int(rng.integers(0, n_cls)),
                    "score": float(rng.random()) * 0.8,
                    "bbox": [float(rng.uniform(0, 45)), float(rng.uniform(0, 25)), 10, 10]})
    return out


def _write_run(run_dir: Path, grouping: str, augment: bool, objects, rng, preds=None) -> list:
    """A finished run through the real evaluation functions: results.json + evaldata.npz.

    ``preds``: contiguous-id results to use instead of random ones. Returns the predictions
    relabelled to safety classes after NMS (lookup (b)), as safety-grouping results.
    """
    from riskmap.engine.bootstrap import PerImageEval, write_eval_data
    from riskmap.engine.evaluation import (
        build_results,
        class_nms,
        remap_to_safety,
        run_cocoeval,
        summary,
    )

    table = load_class_table()
    to_g = {c: c for c in USED} if grouping == "individual" else table.mapping("individual",
                                                                                grouping)
    doc = coco_doc(grouping, [(i, to_g[c], b) for i, c, b in objects if to_g[c]],
                   n_images=N_IMAGES)
    run_dir.mkdir(parents=True)
    gt, _ = write_coco(doc, run_dir, "gt")
    classes = list(table.grouping(grouping).classes)
    preds = _predict(doc, rng) if preds is None else preds
    dataset_ids = [dict(p, category_id=p["category_id"] + 1) for p in preds]
    ev = run_cocoeval(gt, dataset_ids, "bbox")
    flat = {"bbox": summary(ev, classes)}
    evals = {"bbox": PerImageEval.from_cocoeval(ev)}
    remapped = None
    if grouping != "safety":
        to_s = table.to_safety("individual")
        saf_doc = coco_doc("safety", [(i, to_s[c], b) for i, c, b in objects if to_s[c]],
                           n_images=N_IMAGES)
        saf_gt, _ = write_coco(saf_doc, run_dir, "saf")
        remapped = class_nms(remap_to_safety(preds, grouping, classes, saf_gt,
                                             {i: i for i in range(1, N_IMAGES + 1)}), 0.5)
        ev_s = run_cocoeval(saf_gt, remapped, "bbox")
        flat["safety_bbox"] = summary(ev_s, list(table.grouping("safety").classes))
        evals["safety_bbox"] = PerImageEval.from_cocoeval(ev_s)
        remapped = [dict(r, category_id=r["category_id"] - 1) for r in remapped]
    results = build_results(flat, run=run_dir.name, grouping=grouping, augment=augment,
                            dataset="synthetic_test", iterations={"heads": 1, "all": 1},
                            lookup_nms_thresh=0.5)
    (run_dir / "results.json").write_text(json.dumps(results))
    write_eval_data(run_dir / "inference" / "evaldata.npz", evals)
    return remapped


@pytest.fixture(scope="module")
def eval_sweep(tmp_path_factory) -> Path:
    """Six evaluated runs plus safety_plain seeds 1 and 2. safety_plain's predictions are
    individual_plain's relabelled ones, so their paired difference is exactly zero."""
    rng = np.random.default_rng(0)
    sweep = tmp_path_factory.mktemp("evalsweep") / "sweep"
    objects = _scene(rng)
    relabelled = {}
    for grouping in ("individual", "type", "safety"):
        for variant, augment in (("plain", False), ("aug", True)):
            preds = relabelled.get(variant) if grouping == "safety" and variant == "plain" \
                else None
            out = _write_run(sweep / f"{grouping}_{variant}", grouping, augment, objects, rng,
                             preds)
            if grouping == "individual":
                relabelled[variant] = out
    for seed in (1, 2):
        _write_run(sweep / f"safety_plain_s{seed}", "safety", False, objects, rng)
    return sweep


def _results(sweep: Path, name: str) -> dict:
    return json.loads((sweep / name / "results.json").read_text())


def test_intervals_paired_differences_and_seeds(tmp_path, eval_sweep):
    from riskmap.engine.bootstrap import ap50, interval, read_eval_data, resample_counts

    out = tmp_path / "t" / "table2.tex"
    proc = run_tool(TOOL, eval_sweep, "--out", out, "--bootstrap", "400", "--bootstrap-seed", "3")
    assert proc.returncode == 0, proc.stderr
    assert "does not match" not in proc.stderr and "no inference" not in proc.stderr
    csv = read_csv(out.with_suffix(".csv"))
    row = lambda g, sec, c: csv[(csv.grouping == g) & (csv.section == sec) & (csv["class"] == c)]

    # Point estimates are pycocotools' values from results.json.
    for name in ("individual_plain", "type_aug", "safety_plain"):
        grouping, variant = name.rsplit("_", 1)
        for cls, ap in _results(eval_sweep, name)["bbox"]["per_class_AP50"].items():
            if ap is not None:
                assert value(csv, grouping, "class", cls, variant) == pytest.approx(ap, abs=5e-3)
    # Every value has an interval; recomputed by hand for one cell.
    valued = csv[csv.plain.notna() & csv.section.isin(["class", "average", "lookup",
                                                       "lookup_remapped"])]
    assert len(valued) > 20 and valued.plain_lo.notna().all() and valued.plain_hi.notna().all()
    assert (valued.plain_lo <= valued.plain_hi).all() and (valued.plain_lo < valued.plain_hi).any()
    data = read_eval_data(eval_sweep / "safety_aug" / "inference" / "evaldata.npz")["bbox"]
    files = sorted(data.img_files.tolist())
    counts = resample_counts(len(files), 400, 3)[:, data.image_order(files)]
    k = data.classes.tolist().index("human")
    lo, hi = interval(ap50(data, counts)[:, k])
    got = row("safety", "class", "human")
    assert float(got.aug_lo.iloc[0]) == pytest.approx(lo, abs=5e-3)
    assert float(got.aug_hi.iloc[0]) == pytest.approx(hi, abs=5e-3)

    # Paired differences: safety_plain holds individual_plain's relabelled detections, so
    # "trained - lookup (b)" is zero in every resample; lookup (a) differs.
    for s in ("dynamic", "human", "static"):
        d = row("individual", "diff_lookup_remapped", s)
        assert float(d.plain.iloc[0]) == 0 and float(d.plain_lo.iloc[0]) == 0
        assert float(d.plain_hi.iloc[0]) == 0
        trained = _results(eval_sweep, "safety_plain")["bbox"]["per_class_AP50"][s]
        lookup = _results(eval_sweep, "individual_plain")["lookup_mean"][s]
        da = row("individual", "diff_lookup", s)
        assert float(da.plain.iloc[0]) == pytest.approx(trained - lookup, abs=5e-3)
    widths = csv[csv.section == "diff_lookup"].eval("plain_hi - plain_lo")
    assert (widths > 0).any()
    widths = csv[(csv.section == "diff_lookup_remapped") & (csv.grouping == "individual")]
    assert (widths.aug_hi - widths.aug_lo > 0).any()
    assert csv[csv.grouping == "safety"].section.isin(["class", "average"]).all()

    # Seeds: safety_plain has three, the other runs one.
    for cls in ("dynamic", "human", "static"):
        vals = [_results(eval_sweep, n)["bbox"]["per_class_AP50"][cls]
                for n in ("safety_plain", "safety_plain_s1", "safety_plain_s2")]
        r = row("safety", "class", cls)
        assert int(r.plain_seeds_n.iloc[0]) == 3
        assert float(r.plain_seeds_mean.iloc[0]) == pytest.approx(np.mean(vals), abs=5e-3)
        assert float(r.plain_seeds_std.iloc[0]) == pytest.approx(np.std(vals, ddof=1), abs=5e-3)
        assert math.isnan(float(r.aug_seeds_n.iloc[0]))
        assert float(r.plain.iloc[0]) == pytest.approx(vals[0], abs=5e-3)  # seed 0's value
    assert csv[csv.grouping != "safety"].plain_seeds_n.isna().all()

    md = out.with_suffix(".md").read_text()
    assert "| 95% lo | 95% hi |" in md and "seeds mean \u00b1 std (n)" in md
    mean = float(row("safety", "class", "human").plain_seeds_mean.iloc[0])
    assert f"{mean:.2f} \u00b1 " in md and "(3) |" in md
    assert "bootstrap interval over the 12 test images (400 resamples" in md
    assert "class-wise NMS" in md and "IoU > 0.5" in md
    assert "trained on safety" in md
    tex = out.read_text()
    assert r"\scriptsize [" in tex and r"$\pm$" in tex
    check_paper_ready(out, pdflatex(out))

    again = tmp_path / "again" / "table2.tex"
    assert run_tool(TOOL, eval_sweep, "--out", again, "--bootstrap", "400", "--bootstrap-seed",
                    "3", "--quiet").returncode == 0
    assert again.with_suffix(".csv").read_text() == out.with_suffix(".csv").read_text()

    none = tmp_path / "none" / "table2.tex"
    assert run_tool(TOOL, eval_sweep, "--out", none, "--bootstrap", "0", "--quiet").returncode == 0
    plain = read_csv(none.with_suffix(".csv"))
    assert plain[["plain_lo", "plain_hi", "aug_lo", "aug_hi"]].isna().all().all()
    assert "95% lo" not in none.with_suffix(".md").read_text()


def test_eval_data_that_does_not_match_gives_no_interval(tmp_path, eval_sweep):
    sweep = tmp_path / "sweep"
    shutil.copytree(eval_sweep, sweep)
    path = sweep / "type_plain" / "results.json"
    doc = json.loads(path.read_text())
    cls = next(c for c, v in doc["bbox"]["per_class_AP50"].items() if v is not None)
    doc["bbox"]["per_class_AP50"][cls] += 1.0
    path.write_text(json.dumps(doc))
    (sweep / "type_aug" / "inference" / "evaldata.npz").unlink()
    proc = run_tool(TOOL, sweep, "--quiet", "--bootstrap", "50")
    assert proc.returncode == 0, proc.stderr
    assert "type_plain: " in proc.stderr and "does not match its results.json" in proc.stderr
    assert "type_aug: no inference/evaldata.npz" in proc.stderr
    csv = read_csv(sweep / "table2.csv")
    typ = csv[csv.grouping == "type"]
    assert typ[["plain_lo", "aug_lo"]].isna().all().all()
    assert csv[csv.grouping == "individual"].plain_lo.notna().any()


def test_results_without_grouping_are_an_error_naming_the_file(tmp_path, paper):
    sweep = write_sweep(tmp_path, paper)
    path = sweep / "type_aug" / "results.json"
    doc = json.loads(path.read_text())
    del doc["grouping"]
    path.write_text(json.dumps(doc))
    out = tmp_path / "out" / "table2.tex"
    proc = run_tool(TOOL, sweep, "--out", out)
    assert proc.returncode == 2
    assert str(path) in proc.stderr and "grouping" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.parent.exists()


def test_wandb_summary_run_holds_table2(tmp_path, eval_sweep):
    """make_tables --wandb: Table 2 with its intervals, seeds and both lookups, and the curves,
    in the sweep's summary run; the tool writes only the tables (curves.png stays as it was)."""
    env = {k: v for k, v in os.environ.items() if k not in ("WANDB_API_KEY", "WANDB_SERVICE")}
    env.update(WANDB_MODE="offline", WANDB_DIR=str(tmp_path / "wandb"))
    out = tmp_path / "w" / "table2.tex"
    # One run's stage metrics in detectron2's format: the learning curves go along.
    metrics = eval_sweep / "safety_aug" / "heads" / "metrics.json"
    metrics.parent.mkdir(exist_ok=True)
    metrics.write_text("".join(json.dumps({"iteration": i, "total_loss": 3.0 - i / 10,
                                           "time": 0.5}) + "\n" for i in (19, 39)))
    before = sorted(p.name for p in eval_sweep.iterdir())
    # A process of its own: wandb's service of this process is not the tool's.
    proc = run_python(TOOL, eval_sweep, "--out", out, "--bootstrap", "100", "--quiet", "--wandb",
                      timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "wandb: table2, curves logged into summary run" in proc.stderr
    assert "curves.png is left as it was" in proc.stderr
    assert sorted(p.name for p in eval_sweep.iterdir()) == before  # no curves.png written
    runs = offline_runs(tmp_path / "wandb")
    assert list(runs) == ["summary"] and len(runs["summary"]) == 1, runs
    summary = runs["summary"][0]
    assert summary["group"] == eval_sweep.name
    folder = summary["file"].parent
    tables = list(folder.glob("files/media/table/table2_*.table.json"))
    assert len(tables) == 1
    assert list(folder.glob("files/media/images/curves_*.png"))
    logged = json.loads(tables[0].read_text())
    csv = read_csv(out.with_suffix(".csv"))
    assert logged["columns"] == list(csv.columns) and len(logged["data"]) == len(csv)
    cols = logged["columns"]
    for r in logged["data"]:
        if r[:3] == ["safety", "class", "human"]:
            assert r[cols.index("plain")] == pytest.approx(value(csv, "safety", "class",
                                                                 "human", "plain"), abs=5e-3)
            assert r[cols.index("plain_lo")] is not None
            assert r[cols.index("plain_seeds_n")] == 3
            break
    else:
        raise AssertionError("no safety/human row in the logged table")
    # lookups (a) and (b) as summary scalars
    for section in ("lookup", "lookup_remapped"):
        key = f"table2/individual_plain/{section}/static"
        assert summary["summary"][key] == pytest.approx(
            value(csv, "individual", section, "static", "plain"), abs=5e-3), key


def test_the_demo_ends_with_the_summary_run_of_both_tables(tmp_path, eval_sweep, monkeypatch):
    """make demo's last phase logs Table 2 of boxes and of masks into the sweep's summary run,
    in the sweep's wandb/ tree (where its runs log), offline; the project is the runs'. The
    sweep's own end (write_summary) is tests/test_sweep.py's."""
    from riskmap.experiments.demo import DemoSettings, summary_phase

    sweep = tmp_path / "sweep"
    shutil.copytree(eval_sweep, sweep)
    for run in ("individual_plain", "safety_aug"):  # the runs log to wandb, offline
        (sweep / run / "config.yaml").write_text(
            f"RISKMAP:\n  WANDB:\n    PROJECT: riskmap-cpu\n    GROUP: {sweep.name}\n")
    monkeypatch.delenv("WANDB_DIR", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("WANDB_MODE", "offline")
    tables = {k: write_tables(sweep, sweep / f"{k}.tex", bootstrap=Bootstrap(50), task=t)["frame"]
              for k, t in (("frame", "bbox"), ("mask_frame", "segm"))}  # the table phase's
    line = summary_phase(DemoSettings(out=sweep), tables, None)
    assert line and "table2, table2_mask logged" in line
    (doc,) = offline_runs(sweep)["summary"]
    assert doc["group"] == "sweep" and "table2_mask_note" in doc["summary"]
    assert "table2/individual_plain/lookup_remapped/static" in doc["summary"]
    assert list(doc["file"].parent.glob("files/media/table/table2_mask_*.table.json"))
    assert {r.run.project for r in read_wandb_records(doc["file"])
            if r.WhichOneof("record_type") == "run"} == {"riskmap-cpu"}


def test_mask_table_reads_the_segm_values(tmp_path, paper):
    """--task segm: Table 2 of mask AP50, the same rows from results.json's segm entries."""
    from riskmap.experiments.tables import Bootstrap, collect_results, table2_frame

    for results in paper["runs"].values():  # masks at half the boxes' AP50
        results["segm"] = {"per_class_AP50": {c: (None if v is None else v / 2) for c, v in
                                              results["bbox"]["per_class_AP50"].items()}}
        if "lookup_remapped" in results:
            rb = results["lookup_remapped"]["bbox"]["per_class_AP50"]
            results["lookup_remapped"]["segm"] = {"per_class_AP50": {c: v / 2 for c, v in
                                                                     rb.items()}}
    sweep = collect_results(write_sweep(tmp_path, paper))
    boxes = table2_frame(sweep, bootstrap=Bootstrap(0)).set_index(["grouping", "section",
                                                                    "class"])
    masks = table2_frame(sweep, bootstrap=Bootstrap(0), task="segm").set_index(
        ["grouping", "section", "class"])
    for section in ("class", "average", "lookup", "lookup_remapped", "diff_lookup",
                    "diff_lookup_remapped"):
        b = boxes.xs(section, level="section")[["plain", "aug"]]
        m = masks.xs(section, level="section")[["plain", "aug"]]
        assert len(b) and np.allclose(m.to_numpy(), b.to_numpy() / 2, equal_nan=True), section
    assert "on instance masks" in masks.attrs["note"]
    proc = run_tool(TOOL, tmp_path / "paper_sweep", "--task", "segm", "--bootstrap", "0", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "paper_sweep" / "table2_mask.md").is_file()


def test_latex_shows_a_missing_value_as_an_en_dash_and_negatives_with_a_minus():
    from riskmap.experiments.tables.formats import _tex_number

    assert _tex_number(math.nan) == "--"  # was "$-$-": the marker read as a negative number
    assert _tex_number(-2.5) == "$-$2.50" and _tex_number(3.0) == "3.00"
