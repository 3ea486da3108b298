"""Table 2 of the paper from a sweep's run results: LaTeX (booktabs), Markdown and CSV.

A sweep folder holds one folder per run, ``<sweep>/<grouping>_{plain,aug}/``, and a run is
finished when its ``results.json`` exists (AP values in percent, 0-100, ``null`` for NaN).
The table reads, per grouping of the class table, the bbox AP50 of every class with the plain
and the augmented run side by side, the average (mean of the class rows) and, for every grouping
but ``safety``, the "safety class by lookup" rows: the paper's mean of the member classes'
AP50 (``lookup_mean``) and our remapped evaluation (``lookup_remapped``). Rows are sorted
alphabetically within each grouping, as in the paper's Table 2.

Missing runs, unfinished runs and missing values show as an en dash and are reported as
problems; a partial sweep never raises.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import pandas as pd

from riskmap.atomic import write_text
from riskmap.classes import SAFETY, ClassTable, load_class_table

DASH = "\u2013"  # en dash: no value (missing/unfinished run, or no test instances)
VARIANTS = (("plain", False), ("aug", True))  # run-name suffix, results.json "augment"
COLUMN_TITLES = {"plain": "plain", "aug": "augm."}

SECTION_CLASS = "class"
SECTION_AVERAGE = "average"
SECTION_LOOKUP = "lookup"
SECTION_REMAPPED = "lookup_remapped"
SECTION_TITLES = {
    SECTION_LOOKUP: "safety class by lookup",
    SECTION_REMAPPED: "safety class by lookup, remapped evaluation (ours)",
}

METRIC_NOTE = (
    "Class AP50 [%] on bounding boxes over the test split. Values are COCO-style AP50 computed "
    "with pycocotools (101-point interpolated precision per class over the whole split), not "
    "the paper's exact averaging; \"average\" is the mean of the class rows. \"Safety class by "
    "lookup\" is the mean of the member classes' AP50 (the paper's definition); the remapped "
    "rows (ours) evaluate the predictions relabelled to safety classes against the safety "
    "ground truth. Rows are alphabetical within each grouping. "
    f"{DASH}: run missing or unfinished, or no value."
)


def run_name(grouping: str, variant: str) -> str:
    """Run folder name of a grouping and variant ("plain" or "aug"), e.g. ``type_aug``."""
    return f"{grouping}_{variant}"


@dataclass
class SweepResults:
    """The results.json of each expected run (None where missing) and the problems found."""

    sweep_dir: Path
    groupings: tuple[str, ...]
    results: dict[str, dict | None]
    problems: dict[str, str] = field(default_factory=dict)  # run name -> why it has no values
    notes: list[str] = field(default_factory=list)  # values missing inside finished runs

    @property
    def missing(self) -> list[str]:
        return [r for r, v in self.results.items() if v is None]


def _check_results(data, path: Path, grouping: str, augment: bool) -> str | None:
    """Why ``data`` (a parsed results.json) cannot be used for this run, or None."""
    if not isinstance(data, dict):
        return f"{path}: not a JSON object"
    if data.get("grouping", grouping) != grouping:
        return f"{path}: grouping is {data.get('grouping')!r}, the folder name says {grouping!r}"
    if "augment" in data and bool(data["augment"]) != augment:
        return f"{path}: augment is {data['augment']!r}, the folder name says {augment}"
    bbox = data.get("bbox")
    if not isinstance(bbox, dict) or not isinstance(bbox.get("per_class_AP50"), dict):
        return f"{path}: no bbox.per_class_AP50 (rerun the evaluation of this run)"
    return None


def collect_results(sweep_dir: str | os.PathLike, table: ClassTable | None = None) -> SweepResults:
    """Read ``<sweep_dir>/<grouping>_{plain,aug}/results.json`` for every grouping of the table.

    Never raises for missing, unfinished or unreadable runs: they get ``None`` and a problem.
    """
    table = table or load_class_table()
    sweep_dir = Path(sweep_dir)
    out = SweepResults(sweep_dir, table.names, {})
    for grouping in table.names:
        for variant, augment in VARIANTS:
            name = run_name(grouping, variant)
            run_dir = sweep_dir / name
            path = run_dir / "results.json"
            out.results[name] = None
            if not run_dir.is_dir():
                out.problems[name] = f"{run_dir}: run folder missing (run not started)"
                continue
            if not path.is_file():
                out.problems[name] = f"{run_dir}: no results.json (run unfinished)"
                continue
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                out.problems[name] = f"{path}: unreadable ({e}); rerun the evaluation of this run"
                continue
            why = _check_results(data, path, grouping, augment)
            if why:
                out.problems[name] = why
                continue
            out.results[name] = data
    return out


def _number(value) -> float:
    """A results.json value as float; None/NaN/non-numbers become NaN."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return math.nan
    return float(value)


def _lookup(data: dict | None, section: str, safety_class: str) -> float:
    if data is None:
        return math.nan
    if section == SECTION_LOOKUP:
        values = data.get("lookup_mean") or {}
    else:
        values = ((data.get("lookup_remapped") or {}).get("bbox") or {}).get("per_class_AP50") or {}
    return _number(values.get(safety_class))


def table2_frame(sweep: SweepResults, table: ClassTable | None = None) -> pd.DataFrame:
    """Table 2 as a long DataFrame: columns grouping, section, class, plain, aug (AP50 %, NaN).

    ``section`` is ``class``, ``average``, ``lookup`` (mean of members, the paper's) or
    ``lookup_remapped`` (ours); class rows are alphabetical within each grouping.
    Notes on values missing inside finished runs are appended to ``sweep.notes``.
    """
    table = table or load_class_table()
    safety_classes = sorted(table.grouping(SAFETY).classes) if SAFETY in table.names else []
    rows: list[dict] = []
    for grouping in sweep.groupings:
        classes = sorted(table.grouping(grouping).classes)
        runs = {v: sweep.results.get(run_name(grouping, v)) for v, _ in VARIANTS}
        for variant, data in runs.items():
            if data is None:
                continue
            per_class = data["bbox"]["per_class_AP50"]
            name = run_name(grouping, variant)
            absent = [c for c in classes if _number(per_class.get(c)) != _number(per_class.get(c))]
            if absent:
                sweep.notes.append(f"{name}: no AP50 for {', '.join(absent)}")
            extra = sorted(set(per_class) - set(classes))
            if extra:
                sweep.notes.append(
                    f"{name}: classes not in grouping {grouping!r} of the class table ignored: "
                    + ", ".join(extra)
                )
        for cls in classes:
            rows.append({"grouping": grouping, "section": SECTION_CLASS, "class": cls, **{
                v: math.nan if d is None else _number(d["bbox"]["per_class_AP50"].get(cls))
                for v, d in runs.items()
            }})
        class_rows = pd.DataFrame(rows[-len(classes):]) if classes else pd.DataFrame()
        average = {}
        for v, d in runs.items():
            # Classes without a value (no test instances) are left out, as pycocotools does.
            average[v] = math.nan if d is None or class_rows.empty else class_rows[v].mean()
        rows.append({"grouping": grouping, "section": SECTION_AVERAGE, "class": "average",
                     **average})
        if grouping == SAFETY:
            continue
        for section in (SECTION_LOOKUP, SECTION_REMAPPED):
            for s in safety_classes:
                rows.append({"grouping": grouping, "section": section, "class": s,
                             **{v: _lookup(d, section, s) for v, d in runs.items()}})
            for v, d in runs.items():
                if d is not None and all(math.isnan(_lookup(d, section, s))
                                         for s in safety_classes):
                    key = "lookup_mean" if section == SECTION_LOOKUP else "lookup_remapped"
                    sweep.notes.append(f"{run_name(grouping, v)}: results.json has no {key}")
    return pd.DataFrame(rows, columns=["grouping", "section", "class", "plain", "aug"])


def format_ap(value: float | None, missing: str = DASH) -> str:
    """AP in percent with two decimals, rounded half up as decimal arithmetic would.

    Floats such as the mean 55.365 are stored as 55.36499..; rounding at 1e-6 first gives
    the printed value a hand calculation (and the paper) gets.
    """
    if value is None or math.isnan(value):
        return missing
    exact = Decimal(f"{value:.6f}")
    return str(exact.quantize(Decimal("0.01"), rounding=ROUND_HALF_UP))


def _fmt(value: float) -> str:
    return format_ap(value)


def _blocks(frame: pd.DataFrame) -> list[tuple[str, list[list]]]:
    """Per grouping: (name, rows) with rows [section, class, plain, aug], in table order."""
    return [(g, frame[frame.grouping == g][["section", "class", "plain", "aug"]].values.tolist())
            for g in dict.fromkeys(frame.grouping)]


def _layout(frame: pd.DataFrame) -> list[tuple[str, list[list]]]:
    """The paper's side-by-side layout: lines of (kind, cells per grouping).

    kind is ``class``, ``average``, or a lookup section title line (``title:<section>``)
    followed by that section's lines. Cells are (class, plain, aug) or None (empty).
    """
    blocks = _blocks(frame)
    lines: list[tuple[str, list]] = []

    def section(sec: str) -> list[list]:
        return [[r for r in rows if r[0] == sec] for _, rows in blocks]

    for sec in (SECTION_CLASS, SECTION_AVERAGE, SECTION_LOOKUP, SECTION_REMAPPED):
        per_group = section(sec)
        depth = max((len(p) for p in per_group), default=0)
        if depth == 0:
            continue
        if sec in SECTION_TITLES:
            lines.append((f"title:{sec}", []))
        for i in range(depth):
            lines.append((sec, [tuple(p[i][1:]) if i < len(p) else None for p in per_group]))
    return lines


def to_markdown(frame: pd.DataFrame) -> str:
    """Table 2 in the paper's side-by-side layout as a Markdown (GFM) table."""
    groups = [g for g, _ in _blocks(frame)]
    header = []
    for g in groups:
        header += [g, COLUMN_TITLES["plain"], COLUMN_TITLES["aug"]]
    out = ["| " + " | ".join(header) + " |", "|" + "|".join([":--", "--:", "--:"] * len(groups))
           + "|"]
    for kind, cells in _layout(frame):
        if kind.startswith("title:"):
            title = SECTION_TITLES[kind.split(":", 1)[1]]
            out.append("| " + " | ".join([f"*{title}*"] + [""] * (3 * len(groups) - 1)) + " |")
            continue
        row = []
        for c in cells:
            if c is None:
                row += ["", "", ""]
                continue
            vals = [_fmt(c[1]), _fmt(c[2])]
            if kind == SECTION_AVERAGE:
                vals = [v if v == DASH else f"**{v}**" for v in vals]
            row += [c[0], *vals]
        out.append("| " + " | ".join(row) + " |")
    return "\n".join(out) + "\n\n" + METRIC_NOTE + "\n"


def _tex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"),
                 ("#", r"\#"), ("$", r"\$"), ("{", r"\{"), ("}", r"\}")):
        text = text.replace(a, b)
    return text


def _tex_value(value: float, bold: bool = False) -> str:
    text = format_ap(value, missing="--")  # "--": en dash in LaTeX
    return rf"\textbf{{{text}}}" if bold and text != "--" else text


def to_latex(frame: pd.DataFrame, standalone: bool = True) -> str:
    """Table 2 as booktabs LaTeX; ``standalone``: a whole document, else a table environment."""
    groups = [g for g, _ in _blocks(frame)]
    ncol = 3 * len(groups)
    spec = "@{}" + "@{\\hspace{1.5em}}".join(["lrr"] * len(groups)) + "@{}"
    head = " & ".join(rf"\textbf{{{_tex_escape(g)}}} & {COLUMN_TITLES['plain']} & "
                      rf"{COLUMN_TITLES['aug']}" for g in groups)
    caption = (METRIC_NOTE.replace("AP50", "AP$_{50}$").replace("[%]", r"[\%]")
               .replace(DASH, "--"))
    caption = _tex_quotes(caption)
    body = [r"\begin{table}[htbp]", r"\centering", r"\small",
            rf"\caption{{{caption}}}", r"\label{tab:class-ap50}",
            rf"\begin{{tabular}}{{{spec}}}", r"\toprule", head + r" \\", r"\midrule"]
    previous = None
    for kind, cells in _layout(frame):
        if kind.startswith("title:"):
            title = SECTION_TITLES[kind.split(":", 1)[1]]
            body += [r"\midrule", rf"\multicolumn{{{ncol}}}{{@{{}}l}}{{\emph{{{title}}}}} \\"]
            previous = kind
            continue
        if kind == SECTION_AVERAGE and previous == SECTION_CLASS:
            body.append(r"\midrule")
        row = []
        for c in cells:
            if c is None:
                row += ["", "", ""]
                continue
            bold = kind == SECTION_AVERAGE
            row += [_tex_escape(c[0]), _tex_value(c[1], bold), _tex_value(c[2], bold)]
        body.append(" & ".join(row) + r" \\")
        previous = kind
    body += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    table = "\n".join(body) + "\n"
    if not standalone:
        return table
    return ("\\documentclass{article}\n\\usepackage{booktabs}\n"
            "\\usepackage[margin=2cm]{geometry}\n\\begin{document}\n" + table
            + "\\end{document}\n")


def _tex_quotes(text: str) -> str:
    """Straight double quotes to LaTeX's ``...'' pairs."""
    out, opening = [], True
    for ch in text:
        if ch == "\"":
            out.append("``" if opening else "''")
            opening = not opening
        else:
            out.append(ch)
    return "".join(out)


def to_csv(frame: pd.DataFrame) -> str:
    """The long table as CSV: grouping, section, class, plain, aug; no value as an en dash."""
    out = frame.copy()
    for col in ("plain", "aug"):
        out[col] = [format_ap(v) for v in out[col]]
    return out.to_csv(index=False)


def write_tables(sweep_dir: str | os.PathLike, out_tex: str | os.PathLike | None = None,
                 standalone: bool = True, table: ClassTable | None = None) -> dict:
    """Write Table 2 of a sweep as ``out_tex`` plus ``.md`` and ``.csv`` beside it.

    ``out_tex`` defaults to ``<sweep_dir>/table2.tex``. Returns ``{"tex", "md", "csv"}``
    (paths), ``"frame"`` (the long DataFrame), ``"markdown"`` (its text), ``"problems"``
    (run name -> why it has no values) and ``"notes"`` (values missing in finished runs).
    Raises FileNotFoundError only when ``sweep_dir`` itself does not exist.
    """
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"sweep folder {sweep_dir} not found; pass runs/<sweep>")
    table = table or load_class_table()
    out_tex = Path(out_tex) if out_tex is not None else sweep_dir / "table2.tex"
    sweep = collect_results(sweep_dir, table)
    frame = table2_frame(sweep, table)
    markdown = to_markdown(frame)
    paths = {"tex": out_tex, "md": out_tex.with_suffix(".md"), "csv": out_tex.with_suffix(".csv")}
    write_text(paths["tex"], to_latex(frame, standalone=standalone))
    write_text(paths["md"], markdown)
    write_text(paths["csv"], to_csv(frame))
    return {**paths, "frame": frame, "markdown": markdown, "problems": dict(sweep.problems),
            "notes": list(sweep.notes)}
