"""Whole-sweep wall time of Table I on this machine → experiments/bench/sweep.json

    python -m experiments.bench.sweep_bench [--sweep outputs/sweeps/table1_quick ...]   (part of `make bench`)

Reads what every cell of a finished (or partial) `make reproduce-table` sweep recorded about itself
(`result.json`, the run's `metrics.json`): training, data set-up / feature caches and evaluation time
per cell, and their sum, which is the sweep's wall time on the serial `basic` launcher (cells run one
after another on the same 2 cores). Nothing is re-run: a quick sweep takes hours, and its cells
already timed themselves. Cells that were trained before the sweep existed (and were re-used by it)
count with the compute their own run recorded. Missing cells are listed, not estimated. `--sweep`
takes several sweep folders or table JSON files (merged as `vil.table` merges them); cells restored
from a table JSON that kept no timings are listed as untimed and left out of the sums.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "sweep.json"


def summarise(sweep: Path | list[Path]) -> dict:
    from vil.table import METHODS, TASKS, archived_hours, load_cells

    sources = sweep if isinstance(sweep, list) else [sweep]
    cells = load_cells(sources[0] if len(sources) == 1 else sources)
    rows, total = [], {"train": 0.0, "setup": 0.0, "eval": 0.0}
    for c in cells:
        if c["status"] != "done" or c.get("untimed"):
            rows.append({k: c.get(k) for k in ("experiment", "task", "seed", "status")})
            rows[-1]["timing"] = "not recorded" if c.get("untimed") else None
            continue
        tr = c.get("train") or {}
        ev = sum(e.get("wall_seconds") or 0 for e in c.get("eval", {}).values())
        row = {
            "experiment": c["experiment"],
            "task": c["task"],
            "seed": c["seed"],
            "status": "done",
            "train_s": tr.get("fit_seconds") or 0.0,
            "setup_s": tr.get("setup_seconds") or 0.0,
            "eval_s": ev,
            "samples_per_s": tr.get("samples_per_second"),
        }
        row["total_s"] = row["train_s"] + row["setup_s"] + row["eval_s"]
        for k in total:
            total[k] += row[f"{k}_s"]
        rows.append(row)
    seeds = sorted({c["seed"] for c in cells}) or [0]
    expected = {(m, t, s) for m in METHODS for t in TASKS for s in seeds}
    have = {(r["experiment"], r["task"], r["seed"]) for r in rows if r["status"] == "done"}
    missing = sorted(expected - have)
    untimed = [
        f"{r['experiment']}/{r['task']}/seed{r['seed']}" for r in rows if r.get("timing") == "not recorded"
    ]
    archived = {str(f): archived_hours(f) for f in sources if f.is_file()} if untimed else {}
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sweep", type=Path, nargs="+", default=[Path("outputs/sweeps/table1_quick")])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    absent = [s for s in args.sweep if not s.exists()]
    if absent:
        print(f"{absent}: no sweep folder (run `make reproduce-table` first); sweep.json left as it is")
        return
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), **summarise(args.sweep)}
    print(
        f"{res['cells_done']}/{res['cells_expected']} cells: {res['serial_wall_hours_of_done_cells']:.2f} h "
        f"serial ({', '.join(f'{k} {v:.2f} h' for k, v in res['hours'].items())}); missing {res['missing']}"
        + (
            f"; untimed (restored) {len(res['cells_untimed'])}, with their tables' recorded compute "
            f"{res['serial_wall_hours_with_archived']:.2f} h in all"
            if res["cells_untimed"]
            else ""
        )
    )
    tmp = args.out.with_suffix(".json.partial")
    tmp.write_text(json.dumps(res, indent=2))
    os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
