"""Tables 2 (boxes and masks), 3 and 4 as paper-ready LaTeX: each ``--fragment`` compiles in an
A4 two-column article with no float too large and no overfull box, every table has its own
label, numbers carry true minus signs (never ``-0.0``), and maps equal to the classic one in
every figure share its row."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from inprocess import REPO, run_tool

from riskmap.classes import load_class_table
from riskmap.costmap.pipeline.scoring import BIN_NAMES, MapCounts
from riskmap.engine.evaluation import lookup_mean
from riskmap.experiments.costmap_table import CLASSIC, table3_frame, tex_number, write_table3
from riskmap.experiments.navigation_table import GROUND_TRUTH, table4_frame, write_table4
from riskmap.experiments.tables import Bootstrap, collect_results, table2_frame, to_latex

FIXTURE = REPO / "tests" / "data" / "paper_table2.json"
# Runs whose detections never change the map: every figure equals the classic map's.
TWINS = ("individual_plain", "individual_aug", "type_plain", "type_aug")
PAPER = ("\\documentclass[a4paper,twocolumn]{article}\n\\usepackage{booktabs}\n"
         "\\usepackage{graphicx}\n\\usepackage[utf8]{inputenc}\n\\begin{document}\n"
         "%s\nText of the paper.\n\\end{document}\n")


def pdflatex_log(tex: Path) -> str:
    """Compile ``tex`` where it lies; its log (rc 0 asserted)."""
    exe = shutil.which("pdflatex")
    if exe is None:
        pytest.skip("pdflatex missing: run tools/install_system_deps.sh")
    proc = subprocess.run([exe, "-interaction=nonstopmode", "-halt-on-error", tex.name],
                          cwd=tex.parent, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:]
    return tex.with_suffix(".log").read_text(errors="replace")


def in_paper(fragments: list[Path], name: str) -> Path:
    doc = fragments[0].with_name(name)
    doc.write_text(PAPER % "\n".join(f"\\input{{{f.name}}}" for f in fragments))
    return doc


# ---------------------------------------------------------------------------- builders

def paper_sweep(root: Path) -> Path:
    """The paper's Table 2 numbers as a sweep, each run with a second seed (``_s1``)."""
    sweep = root / "sweep"
    for name, results in json.loads(FIXTURE.read_text())["runs"].items():
        if results["grouping"] != "safety":
            results["lookup_mean"] = lookup_mean(results["bbox"]["per_class_AP50"],
                                                 results["grouping"])
        for run, shift in ((name, 0.0), (f"{name}_s1", 1.5)):
            doc = json.loads(json.dumps(results))
            for task in ("bbox", "segm"):
                per_class = (doc.get(task) or {}).get("per_class_AP50") or {}
                for c, v in per_class.items():
                    per_class[c] = None if v is None else v + shift
            (sweep / run).mkdir(parents=True)
            (sweep / run / "results.json").write_text(json.dumps(doc))
    return sweep


def map_counts(seed: int, frames: int = 5) -> list[MapCounts]:
    """Random per-frame counts of one map (3 safety classes, every distance bin)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(frames):
        cells = rng.integers(50, 100, (3, len(BIN_NAMES)))
        hits = (cells * rng.uniform(0.3, 1, cells.shape)).astype(int)
        free = rng.integers(500, 900, len(BIN_NAMES))
        over = (free * rng.uniform(0, 0.2, free.shape)).astype(int)
        out.append(MapCounts(("static", "dynamic", "human"),
                             ("default", "static", "dynamic", "human"),
                             np.stack([hits, cells], -1), np.stack([over, free], -1),
                             rng.integers(0, 50, (len(BIN_NAMES), 4, 4))))
    return out


def table3() -> pd.DataFrame:
    parts = []
    for source, seed in (("test frames", 0), ("fused drive", 10)):
        counts = {CLASSIC: map_counts(seed), "safety_plain": map_counts(seed + 1),
                  "safety_aug": map_counts(seed + 2)}
        counts.update({m: map_counts(seed) for m in TWINS})  # the classic map's counts
        parts.append(table3_frame(counts, source, resamples=200, seed=0))
    return pd.concat(parts, ignore_index=True)


def navigation_records(units: int = 6) -> pd.DataFrame:
    """Per-problem records: individual_plain plans the classic map's paths; safety_plain's
    regret is a hair below zero (it rounds to 0.0, never -0.0)."""
    rng = np.random.default_rng(0)
    dist = {CLASSIC: 0.5, "individual_plain": 0.5, "safety_plain": 1.2, GROUND_TRUTH: 1.5}
    rows = []
    for source in ("test frames", "scenario drives"):
        for u in range(units):
            for g in range(3):
                noise = rng.normal(0, 0.05)
                for m, d in dist.items():
                    d += noise
                    rows.append({"source": source, "unit": f"f{u}", "scenario": "", "goal": g,
                                 "passing": g < 2, "map": m, "found": True, "success": True,
                                 "collision": False, "min_person_m": d, "length_m": 6.0,
                                 "within_05_m": 0.0, "within_10_m": max(0.0, 1.0 - d) * 4,
                                 "min_static_m": 0.8, "truth_cost": 7.0, "length_ratio": 1.0,
                                 "length_vs_classic": 1.0 - 0.1 * (m == "safety_plain"),
                                 "regret_pct": -0.01 if m == "safety_plain" else 0.0,
                                 "plan_ms": 5.0})
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def fragments(tmp_path_factory) -> dict[str, Path]:
    """Each table's ``--fragment``: Table 2 of boxes and of masks by tools/make_tables.py
    (seeds: two print lines per value) and of boxes with intervals too (three), Tables 3
    and 4 by their writers."""
    root = tmp_path_factory.mktemp("latex")
    sweep = paper_sweep(root)
    out = {}
    for task, name in (("bbox", "table2.tex"), ("segm", "table2_mask.tex")):
        r = run_tool("tools/make_tables.py", sweep, "--task", task, "--fragment", "--quiet",
                     "--out", root / name, "--bootstrap", "0")
        assert r.returncode == 0, r.stderr
        out[task] = root / name
    table = load_class_table()
    frame = table2_frame(collect_results(sweep, table), table, Bootstrap(0))
    for v in ("plain", "aug"):  # as the bootstrap gives them, where a run has evaldata.npz
        frame[f"{v}_lo"], frame[f"{v}_hi"] = frame[v] - 7.25, frame[v] + 3.5
    out["bbox intervals"] = root / "table2_intervals.tex"
    out["bbox intervals"].write_text(to_latex(frame, standalone=False))
    out["table3"] = write_table3(table3(), root / "table3.tex", standalone=False)["tex"]
    records = navigation_records()
    out["table4"] = write_table4(table4_frame(records, resamples=200, seed=0), records,
                                 root / "table4.tex", standalone=False)["tex"]
    return out


# ---------------------------------------------------------------------------- tests

@pytest.mark.parametrize("table", ["bbox", "segm", "bbox intervals", "table3", "table4"])
def test_each_fragment_fits_an_a4_two_column_article(fragments, table):
    tex = fragments[table].read_text()
    assert "\\documentclass" not in tex and "\\begin{table*}" in tex
    assert tex.count("\\caption{") == tex.count("\\label{") == tex.count("\\begin{table*}")
    log = pdflatex_log(in_paper([fragments[table]], f"paper_{table.replace(' ', '_')}.tex"))
    assert "too large" not in log and "Overfull \\hbox" not in log, log[-3000:]
    assert "scaled to" not in log  # Table 2 fits unscaled


def test_labels_are_unique_across_every_table(fragments):
    labels = []
    for f in fragments.values():
        labels += re.findall(r"\\label\{([^}]+)\}", f.read_text())
    assert "tab:class-ap50-box" in labels and "tab:class-ap50-mask" in labels
    assert {"tab:costmap-test-frames", "tab:costmap-fused-drive",
            "tab:navigation-test-all", "tab:navigation-drives-passing"} <= set(labels)
    # Table 2 of boxes with and without intervals are two versions of one table
    distinct = [f for k, f in fragments.items() if k != "bbox intervals"]
    labels = [lb for f in distinct for lb in re.findall(r"\\label\{([^}]+)\}", f.read_text())]
    assert len(labels) == len(set(labels)), labels
    log = pdflatex_log(in_paper(distinct, "paper_all.tex"))
    assert "multiply defined" not in log and "too large" not in log


def test_the_tall_table2_is_two_floats_each_with_its_label(fragments):
    tex = fragments["bbox intervals"].read_text()
    assert tex.count("\\begin{table*}") == 2
    assert "\\label{tab:class-ap50-box}" in tex and "\\label{tab:class-ap50-box-lookup}" in tex
    # the note (with the metric's definition) stands under the last float
    assert "pycocotools" in tex.split("\\label{tab:class-ap50-box-lookup}", 1)[1]
    assert fragments["bbox"].read_text().count("\\begin{table*}") == 2  # seeds: tall too


def test_true_minus_signs_and_never_minus_zero(fragments):
    assert tex_number(-0.04) == "0.0" and tex_number(-0.0) == "0.0"
    assert tex_number(-1.25, digits=2) == "$-$1.25" and tex_number(2.0, signed=True) == "+2.0"
    assert tex_number(0.001, signed=True) == "0.0" and tex_number(float("nan")) == "--"
    for f in fragments.values():
        tex = f.read_text()
        body = tex.split("\\label", 1)[1].replace("\\\\[-2pt]", "")  # a line skip
        assert not re.search(r"(?<![\w$])-\d", body), f  # no hyphen as a minus sign
        assert "$-$0.0 " not in body and "$-$0.0]" not in body and "$-$0.0," not in body
    t3 = fragments["table3"].read_text()
    assert "$-$" in t3 and "[$-$" in t3  # negative differences and bounds
    t4 = fragments["table4"].read_text()
    assert "0.0" in t4 and "0.90" in t4


def test_maps_equal_to_classic_share_its_row_with_a_note(fragments):
    t3 = fragments["table3"].read_text()
    for table in t3.split("\\end{table*}")[:-1]:
        caption = re.search(r"\\caption\{(.*)\}\n\\label", table, re.S).group(1)
        assert "classic = " + ", ".join(m.replace("_", "\\_") for m in TWINS) in caption
        assert "Coverage: share" in caption and "over-cost: share" in caption
        assert "95\\,\\% bootstrap interval over frames" in caption
        rows = [ln.split(" & ")[0] for ln in table.splitlines() if ln.endswith("\\\\")]
        assert "classic$^{*}$" in rows
        assert not any(r.startswith(m.replace("_", "\\_")) for r in rows for m in TWINS)
        # safety - lookup rows stay; the twins' zero differences to classic go
        assert "safety\\_plain $-$ individual\\_plain" in rows
        assert not any("individual\\_plain $-$ classic" in r for r in rows)
    t4 = fragments["table4"].read_text()
    assert t4.count("classic = individual\\_plain") == t4.count("\\begin{table*}") == 4
    assert "individual\\_plain &" not in t4 and "classic$^{*}$ &" in t4
    assert "person dist., the minimum distance (m)" in t4


def test_eval_costmap_offers_fragment():
    r = run_tool("tools/eval_costmap.py", "--help")
    assert r.returncode == 0 and "--fragment" in r.stdout
