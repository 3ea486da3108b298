"""Table 2 from run results: fed the paper's per-class numbers, it prints the paper's table."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from riskmap.classes import load_class_table
from riskmap.tables import DASH

REPO = Path(__file__).resolve().parent.parent
FIXTURE = REPO / "tests" / "data" / "paper_table2.json"
TOOL = REPO / "tools" / "make_tables.py"
RUNS = [f"{g}_{v}" for g in ("individual", "type", "safety") for v in ("plain", "aug")]


def lookup_mean(grouping: str, per_class: dict[str, float]) -> dict[str, float]:
    """The paper's "safety class by lookup": mean of the member classes' AP50."""
    members = load_class_table().safety_members(grouping)
    return {s: sum(per_class[c] for c in m) / len(m) for s, m in members.items()}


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
            results["lookup_mean"] = lookup_mean(results["grouping"],
                                                 results["bbox"]["per_class_AP50"])
        (sweep / name).mkdir(parents=True, exist_ok=True)
        (sweep / name / "results.json").write_text(json.dumps(results))
    return sweep


def run_tool(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, timeout=120)


def pdflatex(tex: Path) -> Path:
    exe = shutil.which("pdflatex")
    assert exe, "pdflatex missing: run tools/install_system_deps.sh"
    proc = subprocess.run([exe, "-interaction=nonstopmode", "-halt-on-error", tex.name],
                          cwd=tex.parent, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:]
    pdf = tex.with_suffix(".pdf")
    assert pdf.is_file() and pdf.stat().st_size > 1000
    return pdf


def read_csv(path: Path) -> pd.DataFrame:
    return pd.read_csv(path, na_values=[DASH], keep_default_na=False)


def value(frame, grouping, section, cls, variant):
    row = frame[(frame.grouping == grouping) & (frame.section == section) & (frame["class"] == cls)]
    assert len(row) == 1, (grouping, section, cls)
    return float(row[variant].iloc[0])


def test_paper_numbers_give_the_papers_table(tmp_path, paper):
    sweep = write_sweep(tmp_path, paper)
    out = tmp_path / "out" / "table2.tex"
    proc = run_tool(sweep, "--out", out)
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
    assert run_tool(write_sweep(tmp_path, paper), "--out", out, "--quiet").returncode == 0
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
    proc = run_tool(sweep, "--out", out)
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
    proc = run_tool(empty, "--fragment")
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

    proc = run_tool(tmp_path / "nope", "--out", tmp_path / "x.tex")
    assert proc.returncode == 2 and "nope" in proc.stderr
    assert not (tmp_path / "x.tex").exists() and not (tmp_path / "x.md").exists()


def test_values_missing_inside_a_finished_run(tmp_path, paper):
    sweep = write_sweep(tmp_path, paper)
    path = sweep / "type_plain" / "results.json"
    results = json.loads(path.read_text())
    results["bbox"]["per_class_AP50"]["tools"] = None  # NaN: no test instances
    del results["lookup_mean"]
    path.write_text(json.dumps(results))
    proc = run_tool(sweep, "--quiet")
    assert proc.returncode == 0
    assert "type_plain: no AP50 for tools" in proc.stderr
    assert "type_plain: results.json has no lookup_mean" in proc.stderr
    csv = read_csv(sweep / "table2.csv")
    assert math.isnan(value(csv, "type", "class", "tools", "plain"))
    rest = [v for c, v in paper["runs"]["type_plain"]["bbox"]["per_class_AP50"].items()
            if c != "tools"]
    assert value(csv, "type", "average", "average", "plain") == pytest.approx(
        sum(rest) / len(rest), abs=5e-3)
