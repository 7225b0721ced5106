"""`python -m vil.table <sweep dir | table.json>... [--out DIR] [--layout table1|robustness]`: a sweep's table.

A pure function of one or more sweep folders, or of table JSON files written earlier.

Reads every cell's `result.json` (see vil.sweep), reduces over training seeds and writes
table1.md / table1.csv / table1.tex / table1.png (and table1.json with every number) into the sweep
folder or `--out`. Per (task, method, view): mean ± std over seeds of the per-seed success rate over
its trials, the Wilson 95 % interval of all trials pooled, and the paper's number (the VIL paper, Table I).
Missing cells print as `missing`, failed ones as `failed`; ego-only cells under symmetric / novel
print `n/a` as in the paper. Table I's Markdown adds the insertion reward stages, the 700-step
horizon, the paired comparisons and each cell's own record of its compute. Also the Hydra
callback that runs it at the end of a multirun.

Layouts: `table1` (the paper's seven methods x both tasks, files table1.*) and `robustness`
(conf/sweep/robustness.yaml: the random-init baselines and each robustness mechanism overlay as its
own method, e.g. `act+plucker`, on the tasks present, files robustness.*). A method is the
experiment plus its mechanism tag; results written before mechanisms existed are plain experiments.

A table's JSON keeps every cell's record (without tracebacks), so it is itself an archive: pass it
where a sweep folder goes to merge cells whose folders are gone (a purged cluster scratch, another
machine). JSON files written before they kept records are read back from their rows, exactly where
a row holds a single seed; their cells carry no timings, and the caption says how many.
"""

from __future__ import annotations

from typing import Any

from vil.table.build import build_table
from vil.table.callback import TableCallback
from vil.table.caption import caption
from vil.table.cells import (
    RECIPE_FIELDS,
    archived_hours,
    load_cells,
    load_cells_and_aside,
    merge_sources,
    method_of,
    predates_feature_stats_fix,
    same_recipe,
)
from vil.table.layout import LAYOUTS, MECHANISMS, PAPER, PRETRAINED, ROBUSTNESS, TASKS, VIEWS, paper_value
from vil.table.reduce import cell_cost, comparisons, cost_summary, horizon_rows, reduce
from vil.table.render import comparisons_markdown, compute_markdown, to_csv, to_latex, to_markdown

# and METHODS / COMPARISONS, read from the sweep config when first used (__getattr__)
__all__ = [
    "LAYOUTS", "MECHANISMS", "PAPER", "PRETRAINED", "RECIPE_FIELDS", "ROBUSTNESS", "TASKS", "VIEWS",
    "TableCallback", "archived_hours", "build_table", "caption", "cell_cost", "comparisons",
    "comparisons_markdown", "compute_markdown", "cost_summary", "horizon_rows", "load_cells",
    "load_cells_and_aside", "merge_sources", "method_of", "paper_value", "predates_feature_stats_fix",
    "reduce", "same_recipe", "to_csv", "to_latex", "to_markdown",
]  # fmt: skip


def __getattr__(name: str) -> Any:
    """`METHODS` (experiment -> label, Table I's columns) and `COMPARISONS`, from the sweep's config."""
    from vil.table.layout import table1_comparisons, table1_methods

    if name == "METHODS":
        return table1_methods()
    if name == "COMPARISONS":
        return table1_comparisons()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
