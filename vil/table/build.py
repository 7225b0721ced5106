"""`build_table`: a layout's table files (<stem>.md / .csv / .tex / .json / .png) of one or more sweep
folders or table JSON files. The JSON keeps every cell's record, so it is itself an archive."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vil.core.io import atomic_write_text
from vil.core.plots import plot_table
from vil.table.caption import aside_text, caption
from vil.table.layout import TASKS, VIEWS, Layout, table_layout
from vil.table.reduce import comparisons, horizon_rows, reduce
from vil.table.render import compute_markdown, to_csv, to_latex, to_markdown
from vil.table.sources import load_cells_and_aside, method_of


def build_table(
    sweep_dir: str | Path | Sequence[str | Path], out: str | Path | None = None, layout: str = "table1"
) -> dict[str, Any]:
    """Write <stem>.md / .csv / .tex / .json / .png of the layout (a sweep config's `sweep.table`, see
    vil.table.layout) into `out` (default: the first sweep folder). Several folders are merged (see
    load_cells); of their cells, those of the layout's methods are the table's."""
    lay = table_layout(layout)
    dirs = _sources(sweep_dir)
    cells, aside = load_cells_and_aside(dirs)
    cells = [c for c in cells if lay.shows(method_of(c))]  # merged folders may hold other studies' cells
    tasks = lay.tasks or [t for t in TASKS if any(c["task"] == t for c in cells)] or list(TASKS[:1])
    rows = reduce(cells, lay.rows, tasks, labels=lay.labels)
    cap = caption(cells, rows) + aside_text(aside)
    comps = comparisons(cells, lay.comparisons)
    at = horizon_rows(cells, list(dict.fromkeys(r["method"] for r in rows)), lay.labels)
    out = Path(out or (dirs[0] if dirs[0].is_dir() else dirs[0].parent))
    out.mkdir(parents=True, exist_ok=True)
    # no `rows_at` without extra horizons (the archives of tables without them stay as they were)
    table = {
        "layout": layout,
        "caption": cap,
        "rows": rows,
        "comparisons": comps,
        **({"rows_at": at} if at else {}),
    }
    _write(out, lay, table, cells, aside, tasks)
    return {"rows": rows, "caption": cap, "out": str(out), "n_cells": len(cells), "stem": lay.stem,
            "comparisons": comps}  # fmt: skip


def _sources(sweep_dir: str | Path | Sequence[str | Path]) -> list[Path]:
    """The sources as paths, each a sweep folder or a table JSON file."""
    dirs = [Path(d) for d in ([sweep_dir] if isinstance(sweep_dir, (str, Path)) else sweep_dir)]
    if not dirs:
        raise ValueError("no sweep folder given")
    for d in dirs:
        if not (d.is_dir() or (d.is_file() and d.suffix == ".json")):
            raise FileNotFoundError(f"{d} is neither a sweep folder nor a table JSON file")
    return dirs


def _write(
    out: Path, lay: Layout, table: dict[str, Any], cells: list[dict], aside: list[dict], tasks: Sequence[str]
) -> None:
    """The table's files; its JSON with every cell's record but tracebacks (the archive)."""
    rows, cap = table["rows"], table["caption"]
    per_cell = compute_markdown(cells, lay.rows) if lay.compute else ""
    md = to_markdown(rows, cap, lay.title, table["comparisons"], table.get("rows_at"), per_cell)
    atomic_write_text(out / f"{lay.stem}.md", md)
    atomic_write_text(out / f"{lay.stem}.csv", to_csv(rows))
    atomic_write_text(out / f"{lay.stem}.tex", to_latex(rows, cap))
    records = [{k: v for k, v in c.items() if k != "traceback"} for c in cells]
    other = [{k: v for k, v in c.items() if k != "traceback"} for c in aside]
    atomic_write_text(
        out / f"{lay.stem}.json", json.dumps({**table, "cells": records, "other_recipe": other}, indent=1)
    )
    plot_table(
        rows, list(dict.fromkeys(r["method"] for r in rows)), VIEWS, tasks, out / f"{lay.stem}.png", cap
    )
