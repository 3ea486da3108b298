"""Table 2 of the paper from a sweep's run results: LaTeX (booktabs), Markdown and CSV.

A sweep folder holds one folder per run, ``<sweep>/<grouping>_{plain,aug}/`` (and
``<run>_s<seed>/`` for other seeds); the table puts, per grouping of the class table, every
class's bbox AP50 of the plain and the augmented run side by side, with the "safety class by
lookup" rows, 95% bootstrap intervals over the test images and the mean ± std over seeds.
Missing runs, unfinished runs and missing values show as an en dash and are reported as
problems; a partial sweep never raises. A ``results.json`` without its ``grouping`` raises
ResultsError (bad input, not a partial sweep).

Modules: :mod:`.results` (reading and checking the runs' ``results.json``),
:mod:`.resampling` (bootstrap samples from the runs' ``inference/evaldata.npz``),
:mod:`.rows` (the rows as a long DataFrame: :func:`table2_frame`) and :mod:`.formats`
(Markdown, LaTeX, CSV and :func:`write_tables`).
"""

from riskmap.experiments.tables.formats import (
    COLUMN_TITLES,
    format_ap,
    to_csv,
    to_latex,
    to_markdown,
    write_tables,
)
from riskmap.experiments.tables.results import (
    Bootstrap,
    ResultsError,
    SweepResults,
    collect_results,
)
from riskmap.experiments.tables.rows import (
    COLUMNS,
    DASH,
    METRIC_NOTE,
    SECTION_AVERAGE,
    SECTION_CLASS,
    SECTION_DIFF_LOOKUP,
    SECTION_DIFF_REMAPPED,
    SECTION_LOOKUP,
    SECTION_REMAPPED,
    SECTION_TITLES,
    SECTIONS,
    STAT_SUFFIXES,
    table2_frame,
)

__all__ = [
    "COLUMNS", "COLUMN_TITLES", "DASH", "METRIC_NOTE", "SECTIONS", "SECTION_AVERAGE",
    "SECTION_CLASS", "SECTION_DIFF_LOOKUP", "SECTION_DIFF_REMAPPED", "SECTION_LOOKUP",
    "SECTION_REMAPPED", "SECTION_TITLES", "STAT_SUFFIXES", "Bootstrap", "ResultsError",
    "SweepResults", "collect_results", "format_ap", "table2_frame", "to_csv", "to_latex",
    "to_markdown", "write_tables",
]
