"""Cells reduced to rows: one per (task, method, view), mean ± std over training seeds of each seed's
success rate, the Wilson 95 % interval of all trials pooled; paired comparisons of methods on shared
evaluation seeds; and what each cell recorded of its compute."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vil.cells.cell import train_seconds
from vil.evaluate.metrics import wilson
from vil.evaluate.stats import compare_cells
from vil.table.layout import TASKS, VIEWS, paper_value, table_layout
from vil.table.sources import archived_hours, load_cells, method_of


def reduce(
    cells: Sequence[dict[str, Any]],
    methods: Sequence[str],
    tasks: Sequence[str] = TASKS,
    views: Sequence[str] = VIEWS,
    labels: Mapping[str, str] | None = None,
) -> list[dict[str, Any]]:
    """One row per (task, method, view) of the expected grid, plus any other method found; each row
    labelled by `labels` (a method without a label: its name)."""
    methods = list(methods) + sorted({method_of(c) for c in cells} - set(methods))
    rows = []
    for task in tasks or TASKS:
        for m in methods:
            mine = [c for c in cells if c["task"] == task and method_of(c) == m]
            rows += [_row(task, m, v, mine, (labels or {}).get(m, m)) for v in views]
    return rows


def _row(task: str, method: str, view: str, mine: Sequence[dict[str, Any]], label: str) -> dict[str, Any]:
    """The row of one (task, method, view) from the method's cells of that task (`mine`)."""
    done = [c for c in mine if c["status"] == "done"]
    row: dict[str, Any] = {
        "task": task,
        "method": method,
        "label": label,
        "view": view,
        "paper": paper_value(task, method, view),
        "seeds": sorted(c["seed"] for c in done if view in c["eval"]),
    }
    per_seed = [c["eval"][view] for c in done if view in c["eval"]]
    if per_seed:
        row.update(status="ok", **_pooled(per_seed))
    elif done and view != "same" and all(c.get("protocol", {}).get("conditions") == ["same"] for c in done):
        row["status"] = "n/a"  # no exocentric camera
    elif any(c["status"] == "failed" for c in mine):
        row["status"] = "failed"
        row["error"] = next(c.get("error") for c in mine if c["status"] == "failed")
    elif any(c["status"] == "running" for c in mine):
        row["status"] = "running"
    else:
        row["status"] = "missing"
    return row


def _pooled(per_seed: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean ± std over seeds of each seed's success (%), the trials pooled with their Wilson 95 %
    interval, and the pooled reward stages (%)."""
    rates = [100 * e["success_rate"] for e in per_seed]
    k, n = sum(e["successes"] for e in per_seed), sum(e["n"] for e in per_seed)
    mean = sum(rates) / len(rates)
    std = math.sqrt(sum((r - mean) ** 2 for r in rates) / (len(rates) - 1)) if len(rates) > 1 else None
    lo, hi = wilson(k, n)
    return {
        "mean": mean,
        "std": std,
        "successes": k,
        "trials": n,
        "wilson95": [100 * lo, 100 * hi],
        "per_seed": rates,
        "stage_rates": {
            s: 100 * sum(e["stage_rates"][s] * e["n"] for e in per_seed) / n
            for s in per_seed[0]["stage_rates"]
        },
    }


def comparisons(
    cells: Sequence[dict[str, Any]], pairs: Sequence[tuple[str, str]], views: Sequence[str] = VIEWS
) -> list[dict[str, Any]]:
    """Exact McNemar of method a against b, for each (a, b) of `pairs` (a layout's `comparisons`), per
    task and view over every paired trial (same training seed and evaluation seed), with the smallest
    difference the design detects at 80 % power. A training seed whose cells cannot pair (an archived
    cell kept only counts) is left out and named (`unpaired_seeds`), never estimated."""
    done = [c for c in cells if c["status"] == "done"]
    out = []
    for task in dict.fromkeys(c["task"] for c in done):
        for a, b in pairs:
            ca = [c for c in done if c["task"] == task and method_of(c) == a]
            cb = [c for c in done if c["task"] == task and method_of(c) == b]
            if not ca or not cb:
                continue
            for v in views:
                rec: dict[str, Any] = {"task": task, "a": a, "b": b, "view": v}
                t = compare_cells(ca, cb, [v], partial=True)
                if t is None:
                    have = all(v in c.get("eval", {}) for c in ca + cb)
                    rec["status"] = "unpaired" if have else "n/a"
                else:
                    rec.update(status="ok", **t)
                out.append(rec)
    return out


def cell_cost(c: Mapping[str, Any]) -> dict[str, Any]:
    """One done cell's own record of its compute, in seconds: training (every attempt's where recorded),
    data set-up and feature caches, evaluation (every horizon's rollouts), and their total."""
    tr = c.get("train") or {}
    row = {
        "experiment": c["experiment"],
        "task": c["task"],
        "seed": c["seed"],
        "status": "done",
        "train_s": train_seconds(tr),
        "setup_s": tr.get("setup_seconds") or 0.0,
        "eval_s": sum(e.get("wall_seconds") or 0 for e in c.get("eval", {}).values()),
        "samples_per_s": tr.get("samples_per_second"),
        # trained in several attempts before the fit clock spanned them: the last attempt's time only
        "train_last_attempt_only": not tr.get("fit_attempts") and (c.get("log_attempts") or 1) > 1,
    }
    row["total_s"] = row["train_s"] + row["setup_s"] + row["eval_s"]
    return row


def cost_summary(sweep: Path | list[Path], layout: str = "table1") -> dict:
    """What a sweep's cells recorded of their own compute (training, data set-up / feature caches,
    evaluation), per cell and summed: the sweep's wall time on a serial launcher. Untimed cells
    (restored from a table JSON without timings) are listed and left out of the sums; missing cells
    of the layout's rows (default Table I's) are listed, not estimated (`make bench`:
    experiments/bench/sweep.json)."""
    lay = table_layout(layout)
    sources = sweep if isinstance(sweep, list) else [sweep]
    cells = load_cells(sources[0] if len(sources) == 1 else sources)
    rows, total = [], {"train": 0.0, "setup": 0.0, "eval": 0.0}
    for c in cells:
        if c["status"] != "done" or c.get("untimed"):
            rows.append({k: c.get(k) for k in ("experiment", "task", "seed", "status")})
            rows[-1]["timing"] = "not recorded" if c.get("untimed") else None
            continue
        row = cell_cost(c)
        for k in total:
            total[k] += row[f"{k}_s"]
        rows.append(row)
    seeds = sorted({c["seed"] for c in cells}) or [0]
    expected = {(m, t, s) for m in lay.rows for t in lay.tasks or TASKS for s in seeds}
    have = {(r["experiment"], r["task"], r["seed"]) for r in rows if r["status"] == "done"}
    missing = sorted(expected - have)
    untimed = [
        f"{r['experiment']}/{r['task']}/seed{r['seed']}" for r in rows if r.get("timing") == "not recorded"
    ]
    # a table file's recorded totals count where it supplied an untimed cell (a later table that merged
    # an older one and added timed cells would otherwise count those cells twice)
    untimed_from = {
        c["cell_dir"].split("/", 1)[0] for c in cells if c["status"] == "done" and c.get("untimed")
    }
    archived = {str(f): archived_hours(f) for f in sources if f.is_file() and f.name in untimed_from}
    serial = sum(total.values()) / 3600
    return {
        "sweep": [str(s) for s in sources] if len(sources) > 1 else str(sources[0]),
        "cells_done": len(have),
        "cells_untimed": untimed,
        "cells_expected": len(expected),
        "missing": [f"{m}/{t}/seed{s}" for m, t, s in missing],
        "cells": rows,
        "hours": {k: v / 3600 for k, v in total.items()},
        "serial_wall_hours_of_done_cells": serial,
        # untimed cells: the totals their own table's caption recorded (not split per cell)
        "archived_caption_hours": archived,
        "serial_wall_hours_with_archived": serial + sum(sum(h.values()) for h in archived.values() if h),
        "complete": not missing,
    }


def horizon_rows(
    cells: Sequence[dict[str, Any]], methods: Sequence[str], labels: Mapping[str, str] | None = None
) -> dict[str, list[dict[str, Any]]]:
    """Rows of the cells' evaluations at extra episode lengths (result.json `eval_at`, from
    `sweep.horizons`): {steps: rows of the tasks and methods measured at that length}."""
    out: dict[str, list[dict[str, Any]]] = {}
    for h in sorted({h for c in cells for h in (c.get("eval_at") or {})}, key=int):
        at = [
            {**c, "eval": c["eval_at"][h]}
            for c in cells
            if c["status"] == "done" and h in (c.get("eval_at") or {})
        ]
        tasks = [t for t in TASKS if any(c["task"] == t for c in at)]
        found = [m for m in methods if any(method_of(c) == m for c in at)]
        out[h] = reduce(at, found, tasks, labels=labels)  # `at` holds no method outside `found`
    return out
