"""Results per CPU kind: the demo says which precision its runs trained in and compares its
Table 2 with the recorded run of that precision (docs/demo_table2.csv: float32), or says that
none is recorded; the Table 2 numbers the README and docs/reports.md quote are the CSV's."""

import re

import pandas as pd
import pytest
from inprocess import REPO

from riskmap.experiments.demo import REFERENCE_DIR, TABLE2_REFERENCES, compare_table2

CSV = REPO / "docs" / "demo_table2.csv"
QUOTE = re.compile(r"individual (\d+\.\d)\s+\[(\d+\.\d), (\d+\.\d)\],\s+type (\d+\.\d)\s+"
                   r"\[(\d+\.\d), (\d+\.\d)\],\s+safety (\d+\.\d)\s+\[(\d+\.\d), (\d+\.\d)\]")


def averages() -> list[float]:
    """individual, type, safety: the plain runs' average AP50 and its interval, to 0.1."""
    df = pd.read_csv(CSV)
    out = []
    for grouping in ("individual", "type", "safety"):
        row = df[(df["grouping"] == grouping) & (df["section"] == "average")].iloc[0]
        out += [round(float(row[c]), 1) for c in ("plain", "plain_lo", "plain_hi")]
    return out


def test_the_reference_is_the_docs_csv():
    assert REFERENCE_DIR == REPO / "docs" and TABLE2_REFERENCES == {"fp32": "demo_table2.csv"}


def test_the_demo_compares_with_the_reference_of_its_precision():
    frame = pd.read_csv(CSV).replace("–", float("nan"))
    frame[["plain", "aug"]] = frame[["plain", "aug"]].astype(float)
    lines = compare_table2(frame, "float32")
    assert "trained in float32 (fp32)" in lines[0] and "demo_table2.csv" in lines[0]
    body = {line.split(":")[0].strip(): line for line in lines[1:]}
    assert list(body) == ["individual", "type", "safety"]
    assert "plain 24.6 (reference 24.6, +0.0)" in body["individual"]
    mine = frame.copy()
    mine.loc[(mine["grouping"] == "safety") & (mine["section"] == "average"), "plain"] = 40.16
    assert "plain 40.2 (reference 38.2, +2.0)" in compare_table2(mine, "float32")[3]


def test_without_a_bf16_reference_the_demo_says_so(tmp_path):
    (line,) = compare_table2(pd.DataFrame(), "bf16 autocast")
    assert "no bf16 reference recorded" in line and "fp32 (demo_table2.csv)" in line
    (line,) = compare_table2(pd.DataFrame(), "float32", reference_dir=tmp_path)
    assert "no fp32 reference recorded" in line


@pytest.mark.parametrize("doc", ["README.md", "docs/reports.md"])
def test_quoted_table2_numbers_are_the_csvs(doc):
    text = (REPO / doc).read_text(encoding="utf-8")
    quotes = QUOTE.findall(text)
    assert quotes, f"{doc} quotes no Table 2 averages"
    assert [float(v) for v in quotes[0]] == averages(), (doc, quotes[0])


def test_the_readme_says_which_precision_its_figures_are():
    results = (REPO / "README.md").read_text(encoding="utf-8").split("## Results")[1]
    results = results.split("\n## ")[0]
    assert "train in float32" in re.sub(r"\s+", " ", results)
    assert "no bf16 run is recorded" in re.sub(r"\s+", " ", results)
