"""`build_table`: a layout's table files of one or more sweep folders or table JSON files."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vil.config import sweep_columns
from vil.io import atomic_write_text
from vil.plots import plot_table
from vil.table.caption import caption
from vil.table.cells import load_cells_and_aside, method_of
from vil.table.layout import LAYOUTS, TASKS, VIEWS
from vil.table.reduce import comparisons, horizon_rows, reduce
from vil.table.render import compute_markdown, to_csv, to_latex, to_markdown


def build_table(
    sweep_dir: str | Path | Sequence[str | Path], out: str | Path | None = None, layout: str = "table1"
) -> dict[str, Any]:
    """Write <stem>.md / .csv / .tex / .json / .png of the layout into `out` (default: the first
    sweep folder). Several folders are merged (see load_cells)."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout {layout!r} is not one of {sorted(LAYOUTS)}")
    lay = dict(LAYOUTS[layout])
    if lay["methods"] is None:  # Table I: the experiments its sweep config sweeps
        lay["methods"] = sweep_columns("table1")
    dirs = [Path(d) for d in ([sweep_dir] if isinstance(sweep_dir, (str, Path)) else sweep_dir)]
    if not dirs:
        raise ValueError("no sweep folder given")
    for d in dirs:
        if not (d.is_dir() or (d.is_file() and d.suffix == ".json")):
            raise FileNotFoundError(f"{d} is neither a sweep folder nor a table JSON file")
    cells, aside = load_cells_and_aside(dirs)
    if layout == "robustness":  # merged folders may hold other methods: keep baselines and mechanisms
        cells = [
            c for c in cells if method_of(c) in lay["methods"] or (c.get("mechanism") or "none") != "none"
        ]
    if layout == "pretrained":  # merged with Table I's folders: the study's rows (every EfficientNet
        # experiment and its overlays, `all_effnet_imagenet` too) and the two baselines
        cells = [c for c in cells if method_of(c) in lay["methods"] or "effnet" in method_of(c)]
    tasks = lay["tasks"] or [t for t in TASKS if any(c["task"] == t for c in cells)] or list(TASKS[:1])
    rows = reduce(cells, methods=list(lay["methods"]), tasks=tasks)
    cap = caption(cells, rows)
    if aside:  # shown apart, never averaged in (a changed budget, lr, image size, ...)
        cap += (
            " Not mixed in (trained with another recipe than their row's): "
            + "; ".join(
                f"{method_of(c)} {c['task']} seed {c['seed']} ({c.get('max_steps', '?')} steps)"
                for c in aside
            )
            + "."
        )
    out = Path(out or (dirs[0] if dirs[0].is_dir() else dirs[0].parent))
    out.mkdir(parents=True, exist_ok=True)
    stem = lay["stem"]
    comps = comparisons(cells) if layout == "table1" else []
    at = horizon_rows(cells, list(dict.fromkeys(r["method"] for r in rows)))
    per_cell = compute_markdown(cells, lay["methods"]) if layout == "table1" else ""
    atomic_write_text(out / f"{stem}.md", to_markdown(rows, cap, lay["title"], comps, at, per_cell))
    atomic_write_text(out / f"{stem}.csv", to_csv(rows))
    atomic_write_text(out / f"{stem}.tex", to_latex(rows, cap))
    records = [{k: v for k, v in c.items() if k != "traceback"} for c in cells]  # the archive (see above)
    other = [{k: v for k, v in c.items() if k != "traceback"} for c in aside]
    atomic_write_text(
        out / f"{stem}.json",
        json.dumps(
            {
                "layout": layout,
                "caption": cap,
                "rows": rows,
                "comparisons": comps,
                **({"rows_at": at} if at else {}),  # absent without extra horizons (archives unchanged)
                "cells": records,
                "other_recipe": other,
            },  # fmt: skip
            indent=1,
        ),
    )
    methods = list(dict.fromkeys(r["method"] for r in rows))
    plot_table(rows, methods, VIEWS, tasks, out / f"{stem}.png", cap)
    return {"rows": rows, "caption": cap, "out": str(out), "n_cells": len(cells), "stem": stem,
            "comparisons": comps}  # fmt: skip
