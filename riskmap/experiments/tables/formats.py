"""Table 2 as Markdown (GFM), booktabs LaTeX and CSV, and ``write_tables`` (all three)."""

from __future__ import annotations

import math
import os
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import pandas as pd

from riskmap.classes import ClassTable, load_class_table
from riskmap.engine.run_files import VARIANTS
from riskmap.experiments.tables.results import Bootstrap, ResultsError, collect_results
from riskmap.experiments.tables.rows import (
    DASH,
    METRIC_NOTE,
    SECTION_AVERAGE,
    SECTION_CLASS,
    SECTION_TITLES,
    SECTIONS,
    table2_frame,
)
from riskmap.utils.atomic import beside, write_text

COLUMN_TITLES = {"plain": "plain", "aug": "augm."}


def format_ap(value: float | None, missing: str = DASH, decimals: int = 2) -> str:
    """AP in percent with two decimals, rounded half up as decimal arithmetic would.

    Floats such as the mean 55.365 are stored as 55.36499..; rounding at 1e-6 first gives
    the printed value a hand calculation (and the paper) gets.
    """
    if value is None or math.isnan(value):
        return missing
    exact = Decimal(f"{value:.6f}")
    text = str(exact.quantize(Decimal(1).scaleb(-decimals), rounding=ROUND_HALF_UP))
    return "0." + "0" * decimals if text.lstrip("-") == "0." + "0" * decimals else text


def _fmt(value: float) -> str:
    return format_ap(value)


def _note(frame: pd.DataFrame) -> str:
    return frame.attrs.get("note", METRIC_NOTE)


def _has(frame: pd.DataFrame, suffix: str) -> bool:
    cols = [f"{v}_{suffix}" for v in VARIANTS]
    return all(c in frame for c in cols) and frame[cols].notna().any().any()


def _blocks(frame: pd.DataFrame) -> list[tuple[str, list[dict]]]:
    """Per grouping: (name, row records) in table order."""
    return [(g, frame[frame.grouping == g].to_dict("records"))
            for g in dict.fromkeys(frame.grouping)]


def _layout(frame: pd.DataFrame) -> list[tuple[str, list]]:
    """The paper's side-by-side layout: lines of (kind, cells per grouping).

    kind is ``class``, ``average``, or a section title line (``title:<section>``) followed
    by that section's lines. Cells are row records or None (empty).
    """
    blocks = _blocks(frame)
    lines: list[tuple[str, list]] = []
    for sec in SECTIONS:
        per_group = [[r for r in rows if r["section"] == sec] for _, rows in blocks]
        depth = max((len(p) for p in per_group), default=0)
        if depth == 0:
            continue
        if sec in SECTION_TITLES:
            lines.append((f"title:{sec}", []))
        for i in range(depth):
            lines.append((sec, [p[i] if i < len(p) else None for p in per_group]))
    return lines


def _seeds_text(rec: dict, variant: str, pm: str = " \u00b1 ") -> str:
    n = rec.get(f"{variant}_seeds_n")
    if n is None or (isinstance(n, float) and math.isnan(n)):
        return DASH
    return (f"{format_ap(rec[f'{variant}_seeds_mean'])}{pm}"
            f"{format_ap(rec[f'{variant}_seeds_std'])} ({int(n)})")


def to_markdown(frame: pd.DataFrame) -> str:
    """Table 2 in the paper's side-by-side layout as a Markdown (GFM) table.

    Interval bounds and the mean ± std over seeds get their own columns where present.
    """
    groups = [g for g, _ in _blocks(frame)]
    ci, seeds = _has(frame, "lo"), _has(frame, "seeds_n")
    per_variant = 1 + 2 * ci + seeds
    header, align = [], []
    for g in groups:
        header.append(g)
        align.append(":--")
        for v in VARIANTS:
            header.append(COLUMN_TITLES[v])
            if ci:
                header += ["95% lo", "95% hi"]
            if seeds:
                header.append("seeds mean \u00b1 std (n)")
            align += ["--:"] * per_variant
    width = len(header)
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    for kind, cells in _layout(frame):
        if kind.startswith("title:"):
            title = SECTION_TITLES[kind.split(":", 1)[1]]
            out.append("| " + " | ".join([f"*{title}*"] + [""] * (width - 1)) + " |")
            continue
        row = []
        for c in cells:
            if c is None:
                row += [""] * (1 + 2 * per_variant)
                continue
            row.append(c["class"])
            for v in VARIANTS:
                value = _fmt(c[v])
                if kind == SECTION_AVERAGE and value != DASH:
                    value = f"**{value}**"
                row.append(value)
                if ci:
                    row += [_fmt(c[f"{v}_lo"]), _fmt(c[f"{v}_hi"])]
                if seeds:
                    row.append(_seeds_text(c, v))
        out.append("| " + " | ".join(row) + " |")
    return "\n".join(out) + "\n\n" + _note(frame) + "\n"


def _tex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"),
                 ("#", r"\#"), ("$", r"\$"), ("{", r"\{"), ("}", r"\}"),
                 ("<", r"\textless{}"), (">", r"\textgreater{}")):
        text = text.replace(a, b)
    return text.replace("\u2212", "$-$").replace("\u00b1", r"$\pm$")


def _tex_number(value: float, decimals: int = 2) -> str:
    text = format_ap(value, missing="--", decimals=decimals)  # "--": en dash in LaTeX
    if text == "--":  # the missing marker, not a negative number
        return text
    return "$-$" + text[1:] if text.startswith("-") else text


def _tex_value(rec: dict, variant: str, bold: bool = False) -> str:
    r"""One cell: the value, below it in ``\scriptsize`` the interval and the mean ± std over
    seeds (a one-column ``tabular`` per cell: only booktabs and graphicx are needed)."""
    text = _tex_number(rec[variant])
    if bold and text != "--":
        text = rf"\textbf{{{text}}}"
    extra = []
    lo, hi = rec.get(f"{variant}_lo", math.nan), rec.get(f"{variant}_hi", math.nan)
    if not (math.isnan(lo) or math.isnan(hi)):
        extra.append(f"[{_tex_number(lo, 1)}, {_tex_number(hi, 1)}]")
    n = rec.get(f"{variant}_seeds_n", math.nan)
    if not math.isnan(n):
        extra.append(f"{_tex_number(rec[f'{variant}_seeds_mean'], 1)}$\\pm$"
                     f"{_tex_number(rec[f'{variant}_seeds_std'], 1)} ({int(n)})")
    if extra and text != "--":
        # Each line of the cell gets the table font's strut: pulled up to the small print's.
        lines = [text, *(rf"\scriptsize {e}" for e in extra)]
        text = r"\begin{tabular}[t]{@{}r@{}}" + r" \\[-2pt] ".join(lines) + r"\end{tabular}"
    return text


def _tex_caption_and_note(frame: pd.DataFrame) -> tuple[str, str]:
    """The note's first sentence (the caption) and the rest (the paragraph under the table)."""
    text = _tex_escape(_tex_quotes(_note(frame))).replace("AP50", "AP$_{50}$")
    text = text.replace(DASH, "--")
    first, _, rest = text.partition(". ")
    return first.rstrip(".") + ".", rest.strip()


# Where the table is wider than the line, it is scaled down to it; the log says by how much
# ("riskmap table2: ... scaled"), which tests/test_tables.py reads.
_FIT_TO_LINE = (r"\ifdim\wd0>\linewidth\typeout{riskmap table2: \the\wd0 \space wide, "
                r"scaled to \the\linewidth}\resizebox{\linewidth}{!}{\usebox0}"
                r"\else\typeout{riskmap table2: \the\wd0 \space wide, fits \the\linewidth}"
                r"\usebox0\fi")


TASK_LABELS = {"bbox": "box", "segm": "mask"}


def latex_label(frame: pd.DataFrame) -> str:
    """The ``\\label`` of a Table 2: ``tab:class-ap50-box`` (boxes) or ``tab:class-ap50-mask``."""
    return f"tab:class-ap50-{TASK_LABELS[frame.attrs.get('task', 'bbox')]}"


def _tex_float(lines: list[tuple[str, list]], groups: list[str], caption: str, label: str,
               note: str) -> list[str]:
    """One ``table*`` of Table 2 holding the layout ``lines``."""
    ncol = 3 * len(groups)
    spec = "@{}" + "@{\\hspace{1em}}".join(["lrr"] * len(groups)) + "@{}"
    head = " & ".join(rf"\textbf{{{_tex_escape(g)}}} & {COLUMN_TITLES['plain']} & "
                      rf"{COLUMN_TITLES['aug']}" for g in groups)
    body = [r"\begin{table*}[htbp]", r"\centering", r"\footnotesize",
            rf"\caption{{{caption}}}", rf"\label{{{label}}}",
            r"\setlength{\tabcolsep}{4pt}", r"\sbox0{%",
            rf"\begin{{tabular}}{{{spec}}}", r"\toprule", head + r" \\", r"\midrule"]
    previous = None
    for kind, cells in lines:
        if kind.startswith("title:"):
            title = _tex_escape(SECTION_TITLES[kind.split(":", 1)[1]])
            if previous is not None:
                body.append(r"\midrule")
            body.append(rf"\multicolumn{{{ncol}}}{{@{{}}l}}{{\emph{{{title}}}}} \\")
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
            row += [_tex_escape(c["class"]), _tex_value(c, "plain", bold),
                    _tex_value(c, "aug", bold)]
        body.append(" & ".join(row) + r" \\")
        previous = kind
    body += [r"\bottomrule", r"\end{tabular}}", _FIT_TO_LINE]
    if note:
        body += [r"\par\smallskip", r"\begin{minipage}{\linewidth}\footnotesize", note,
                 r"\end{minipage}"]
    body.append(r"\end{table*}")
    return body


def to_latex(frame: pd.DataFrame, standalone: bool = True) -> str:
    """Table 2 as booktabs LaTeX; ``standalone``: a whole document, else the ``table*``
    floats alone (``--fragment``, to ``\\input`` in a paper).

    A short ``\\caption`` (the metric), the table in ``\\footnotesize``, then the full note as
    a paragraph under it; ``\\label`` :func:`latex_label` (box and mask tables differ).
    Intervals and seed statistics stand in ``\\scriptsize`` under each value; such a table
    with lookup rows is two floats, the class rows (``<label>``) and the lookup rows
    (``<label>-lookup``, the note under it), each of which fits the page of an A4
    two-column article. A table wider than the line is scaled down to it (``\\resizebox``:
    a document that ``\\input``s the fragment loads graphicx). ``table*``: across both
    columns of a two-column paper, a plain float in a one-column one.
    """
    groups = [g for g, _ in _blocks(frame)]
    caption, note = _tex_caption_and_note(frame)
    label = latex_label(frame)
    lines = _layout(frame)
    split = next((i for i, (kind, _) in enumerate(lines) if kind.startswith("title:")), None)
    tall = _has(frame, "lo") or _has(frame, "seeds_n")  # three print lines per row
    if tall and split:
        body = _tex_float(lines[:split], groups, caption, label, "")
        lookup = caption.rstrip(".") + ": safety class by lookup."
        body += _tex_float(lines[split:], groups, lookup, f"{label}-lookup", note)
    else:
        body = _tex_float(lines, groups, caption, label, note)
    table = "\n".join(body) + "\n"
    if not standalone:
        return table
    return latex_document(table, ("booktabs", "graphicx"), margin="2cm")


def latex_document(body: str, packages=("booktabs",), margin: str = "1.5cm") -> str:
    """``body`` (LaTeX floats) as a whole article that ``pdflatex`` compiles: ``packages``,
    UTF-8 input where the tables print en dashes and minus signs, ``margin`` on every side."""
    uses = "".join(f"\\usepackage{{{p}}}\n" for p in packages)
    return ("\\documentclass{article}\n" + uses + "\\usepackage[utf8]{inputenc}\n"
            f"\\usepackage[margin={margin}]{{geometry}}\n\\begin{{document}}\n" + body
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
    """The long table as CSV (``COLUMNS``): values two decimals, no value as an en dash."""
    out = frame.copy()
    for col in out.columns[3:]:
        if col.endswith("_seeds_n"):
            out[col] = [DASH if math.isnan(v) else str(int(v)) for v in out[col]]
        else:
            out[col] = [format_ap(v) for v in out[col]]
    return out.to_csv(index=False)


def write_tables(sweep_dir: str | os.PathLike, out_tex: str | os.PathLike | None = None,
                 standalone: bool = True, table: ClassTable | None = None,
                 bootstrap: Bootstrap | None = None, task: str = "bbox") -> dict:
    """Write Table 2 of a sweep as ``out_tex`` plus ``.md`` and ``.csv`` beside it
    (``task`` ``segm``: of mask AP50 instead of boxes').

    ``out_tex`` defaults to ``<sweep_dir>/table2.tex``; ``bootstrap`` defaults to
    ``Bootstrap()`` (1000 resamples, seed 0, 95%). Returns ``{"tex", "md", "csv"}``
    (paths), ``"frame"`` (the long DataFrame), ``"markdown"`` (its text), ``"problems"``
    (run name -> why it has no values) and ``"notes"`` (values missing in finished runs).
    Raises FileNotFoundError when ``sweep_dir`` does not exist and ResultsError for a
    results.json without grouping, before writing anything.
    """
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"sweep folder {sweep_dir} not found; pass runs/<sweep>")
    table = table or load_class_table()
    out_tex = Path(out_tex) if out_tex is not None else sweep_dir / "table2.tex"
    sweep = collect_results(sweep_dir, table)
    frame = table2_frame(sweep, table, bootstrap, task)
    markdown = to_markdown(frame)
    try:
        md, csv = beside(out_tex, ".md", ".csv")
    except ValueError as e:
        raise ResultsError(str(e)) from None
    paths = {"tex": out_tex, "md": md, "csv": csv}
    write_text(paths["tex"], to_latex(frame, standalone=standalone))
    write_text(paths["md"], markdown)
    write_text(paths["csv"], to_csv(frame))
    return {**paths, "frame": frame, "markdown": markdown, "problems": dict(sweep.problems),
            "notes": list(sweep.notes)}
