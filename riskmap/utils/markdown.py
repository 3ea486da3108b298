"""A few lines out of a long Markdown report: what ``tools/eval_costmap.py`` and
``tools/eval_navigation.py`` print (the whole Markdown stays in the file they write)."""

from __future__ import annotations

from collections.abc import Sequence


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_summary(md: str, columns: Sequence[str] | None = None) -> list[str]:
    """Every ``### `` heading of ``md`` (without the hashes) and the first table under it, as
    Markdown lines cut to ``columns`` (the first column, the row's name, always kept; columns
    the table lacks are skipped; None: every column). Text between the tables is left out."""
    lines, out = md.splitlines(), []
    for i, line in enumerate(lines):
        if not line.startswith("### "):
            continue
        out.append(line[4:].strip())
        j = i + 1
        while j < len(lines) and not lines[j].startswith(("|", "### ")):
            j += 1
        table = []
        while j < len(lines) and lines[j].startswith("|"):
            table.append(_cells(lines[j]))
            j += 1
        if not table:
            continue
        head = table[0]
        keep = [0] + [k for k, name in enumerate(head) if k and (columns is None
                                                                 or name in columns)]
        for row in table:
            out.append("| " + " | ".join(row[k] for k in keep if k < len(row)) + " |")
    return out
