"""The pretrained-trunk study's report: table and pre-registered verdicts -> experiments/pretrained/results/.

    python -m experiments.pretrained.report [SWEEP_DIR ...] [--out DIR]

Default sources: `outputs/sweeps/pretrained_quick` (the study's cells), `outputs/sweeps/table1_quick` and
the archived Table I (`experiments/table1/quick/table1.json`) for the `act` and `vil` baselines. Writes pretrained.{md,csv,tex,json,png} (vil.table's `pretrained`
layout) and verdicts.{md,json}: for each hypothesis of README.md the paired difference, the exact
McNemar p on the shared evaluation seeds, the smallest difference the design detects at 80 % power,
and supported / refuted / undecided by the bounds written before the first cell.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vil.evaluate.stats import compare_cells
from vil.table import build_table, load_cells, method_of

HERE = Path(__file__).resolve().parent
SHIFTED = ("symmetric", "novel")
# the live sweep folders first; then the report's own last table JSON, which keeps every cell's record
# (with per-trial outcomes), so cells whose outputs/ were lost with their machine stay in the study
SOURCES = (
    "outputs/sweeps/pretrained_quick",
    "outputs/sweeps/table1_quick",
    "experiments/pretrained/results/pretrained.json",
    "experiments/table1/quick/table1.json",
)
SEEDS = (0, 1, 2)  # the protocol's training seeds (README: core pair x 3 seeds)

# (id, task, method a, method b, supported if diff >= this (points) with p < 0.05, refuted if diff < this)
COMPARISONS = [
    ("P1", "transfer_cube", "vil_effnet_imagenet", "vil_effnet_random", 15.0, 5.0),
    ("P2", "insertion", "vil_effnet_imagenet", "vil_effnet_random", 15.0, 5.0),
    ("P3", "transfer_cube", "vil_effnet_imagenet", "vil_effnet_imagenet_ft", 10.0, 0.0),
]
ZERO_SHOT = ("vil_effnet_imagenet", "all_effnet_imagenet", "vil_effnet_imagenet+arm_removal",
             "vil_effnet_imagenet+plucker")  # fmt: skip


def compare(cells: Sequence[dict[str, Any]], task: str, a: str, b: str, views=SHIFTED) -> dict[str, Any]:
    """Method a against b on `views` pooled: paired McNemar over every shared training and evaluation seed."""
    done = [c for c in cells if c["status"] == "done" and c["task"] == task]
    ca, cb = [c for c in done if method_of(c) == a], [c for c in done if method_of(c) == b]
    if not ca or not cb:
        return {"status": "missing", "have": {a: len(ca), b: len(cb)}}
    t = compare_cells(ca, cb, views)
    if t is None:
        return {"status": "unpaired", "why": "per-trial outcomes missing or evaluation seeds differ"}
    return {
        "status": "ok",
        "seeds": t["seeds"],
        "n_pairs": t["n"],
        "rate_a": 100 * t["rate_a"],
        "rate_b": 100 * t["rate_b"],
        "diff": 100 * t["diff"],
        "a_only": t["a_only"],
        "b_only": t["b_only"],
        "p": t["p"],
        "detectable_80": None if t["detectable_80"] is None else 100 * t["detectable_80"],
    }


def verdict(c: dict[str, Any], support: float, refute: float) -> str:
    if c["status"] != "ok":
        return f"pending ({c['status']})"
    if c["diff"] >= support and c["p"] < 0.05:
        return "supported"
    if c["diff"] < refute:
        return "refuted"
    return "undecided"


def verdicts(cells: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for hid, task, a, b, support, refute in COMPARISONS:
        c = compare(cells, task, a, b)
        v = verdict(c, support, refute)
        if c["status"] == "ok" and c["seeds"] != list(SEEDS):  # the protocol's seeds are not all in
            v += f" (provisional: training seeds {c['seeds']} of {list(SEEDS)})"
        out.append({"id": hid, "task": task, "a": a, "b": b, **c, "verdict": v})
    best = None  # P4: a zero-shot combination at >= 80 % on both shifted cube views (seeds pooled)
    for m in ZERO_SHOT:
        mine = [
            c for c in cells if c["status"] == "done" and c["task"] == "transfer_cube" and method_of(c) == m
        ]
        if not mine:
            continue
        rates = {}
        for v in SHIFTED:
            k = sum(c["eval"][v]["successes"] for c in mine if v in c["eval"])
            n = sum(c["eval"][v]["n"] for c in mine if v in c["eval"])
            rates[v] = 100 * k / n if n else 0.0
        if best is None or min(rates.values()) > min(best[1].values()):
            best = (m, rates, sorted(c["seed"] for c in mine))
    if best is None:
        out.append({"id": "P4", "verdict": "pending (missing)"})
    else:
        ok = all(r >= 80 for r in best[1].values())
        v = "supported" if ok else "refuted" if len(best[2]) >= 3 else "undecided"
        if best[2] != list(SEEDS):
            v += f" (provisional: training seeds {best[2]} of {list(SEEDS)}; secondary overlays not run)"
        out.append({"id": "P4", "best": best[0], "rates": best[1], "seeds": best[2], "verdict": v})
    return out


def to_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["# Pre-registered verdicts (experiments/pretrained/README.md)", "",
             "| id | comparison | seeds | pairs | rate a | rate b | a − b | a only / b only | McNemar p | "
             "detectable at 80 % | verdict |", "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        if r["id"] == "P4":
            if "best" in r:
                rates = ", ".join(f"{v} {x:.1f}" for v, x in r["rates"].items())
                lines.append(f"| P4 | best zero-shot: {r['best']} ({rates}) | {r['seeds']} | | | | | | | | "
                             f"{r['verdict']} |")  # fmt: skip
            else:
                lines.append(f"| P4 | zero-shot overlays on the cube | | | | | | | | | {r['verdict']} |")
            continue
        what = f"{r['a']} vs {r['b']} ({r['task']}, symmetric + novel)"
        if r["status"] != "ok":
            lines.append(f"| {r['id']} | {what} | | | | | | | | | {r['verdict']} |")
            continue
        det = "n/a" if r["detectable_80"] is None else f"{r['detectable_80']:.1f}"
        lines.append(
            f"| {r['id']} | {what} | {r['seeds']} | {r['n_pairs']} | {r['rate_a']:.1f} | {r['rate_b']:.1f} | "
            f"{r['diff']:+.1f} | {r['a_only']} / {r['b_only']} | {r['p']:.3g} | {det} | {r['verdict']} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.pretrained.report", description=__doc__.splitlines()[0]
    )
    ap.add_argument("sweep_dir", nargs="*", default=list(SOURCES))
    ap.add_argument("--out", default=str(HERE / "results"))
    a = ap.parse_args(argv)
    dirs = [Path(d) for d in a.sweep_dir if Path(d).exists()]
    if not dirs:
        raise SystemExit(f"none of {a.sweep_dir} exists: run `make pretrained` (or its sweep) first")
    out = Path(a.out)
    build_table(dirs, out, layout="pretrained")
    rows = verdicts(load_cells(dirs))
    (out / "verdicts.json").write_text(json.dumps(rows, indent=1))
    (out / "verdicts.md").write_text(to_markdown(rows))
    print(to_markdown(rows))


if __name__ == "__main__":
    main()
