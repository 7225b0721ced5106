"""`python -m vil.table <sweep dir | table.json>... [--out DIR] [--layout SWEEP]`: a sweep's table.
A pure function of sweep folders or of table JSON files written earlier: it reads every cell's
`result.json` (`sources`), reduces over training seeds (`reduce`: per task, method and view, mean ± std
over seeds of the per-seed success rate, the Wilson 95 % interval of all trials pooled, and the paper's
number; the caption states the rule) and writes <stem>.md / .csv / .tex / .png / .json into the sweep
folder or `--out`. Missing cells print as `missing`, failed ones as `failed`, ego-only cells under
symmetric / novel as `n/a`; a layout is a sweep config's `sweep.table`. A table's JSON keeps every
cell's record, so it is an archive to pass where a sweep folder goes; `TableCallback` writes the table
when a multirun ends. User guide: docs/sweeps.md."""

from __future__ import annotations

from vil.table.build import build_table
from vil.table.callback import TableCallback
from vil.table.caption import caption
from vil.table.layout import PAPER, TASKS, VIEWS, Layout, layouts, paper_value, table_layout
from vil.table.reduce import cell_cost, comparisons, cost_summary, horizon_rows, reduce
from vil.table.render import comparisons_markdown, compute_markdown, to_csv, to_latex, to_markdown
from vil.table.sources import (
    RECIPE_FIELDS,
    archived_hours,
    load_cells,
    load_cells_and_aside,
    merge_sources,
    method_of,
    predates_feature_stats_fix,
    same_recipe,
)

__all__ = [
    "PAPER", "RECIPE_FIELDS", "TASKS", "VIEWS", "Layout", "TableCallback", "archived_hours", "build_table",
    "caption", "cell_cost", "comparisons", "comparisons_markdown", "compute_markdown", "cost_summary",
    "horizon_rows", "layouts", "load_cells", "load_cells_and_aside", "merge_sources", "method_of",
    "paper_value", "predates_feature_stats_fix", "reduce", "same_recipe", "table_layout", "to_csv",
    "to_latex", "to_markdown",
]  # fmt: skip
