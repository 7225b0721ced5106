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

from vil.table import cost_summary as summarise

OUT = Path(__file__).resolve().parent / "sweep.json"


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
