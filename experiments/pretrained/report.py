"""The pretrained-trunk study's report: table and pre-registered verdicts -> experiments/pretrained/results/.

    python -m experiments.pretrained.report [SWEEP_DIR ...] [--out DIR]

Default sources: `outputs/sweeps/pretrained_quick` (the study's cells), `outputs/sweeps/table1_quick` and
the archived Table I (`experiments/table1/results/quick/table1.json`) for the `act` and `vil` baselines. Writes pretrained.{md,csv,tex,json,png} (vil.table's `pretrained`
layout) and verdicts.{md,json}: for each hypothesis of README.md the paired difference, the exact
McNemar p on the shared evaluation seeds, the smallest difference the design detects at 80 % power,
and supported / refuted / undecided by the bounds written before the first cell.

Also, from the study's cell folders (`<cell>/eval/...`): ablation.{md,json}, the feature ablation
(`ablate=[exocentric]`, `<cell>/eval/ablate-<slots>/<view>/`) against the normal evaluation of the same
policy on the same evaluation seeds (paired exact McNemar, `vil.evaluate.stats.compare_cells`), and
grid.{md,json,png}, the viewpoint grid (`<cell>/eval/grid/`) of the core pair side by side. Their JSON
files keep every record with its per-trial outcomes and are read back as sources (see SOURCES), so
they survive a lost outputs/ folder; a record found live wins over the archived one. How they are
read, paired and tabulated is library code (`vil.report.paired`); this file holds the study's plan
(`PLAN`) and its hypotheses.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vil.core.io import atomic_write_json, atomic_write_text
from vil.report.paired import (
    Plan,
    archived,
    bounded_verdict,
    compare,
    live_ablation,
    live_grids,
    merge,
    write_ablation,
    write_grid,
)
from vil.report.pooled import SHIFTED
from vil.table import build_table, load_cells, method_of

HERE = Path(__file__).resolve().parent
# the live sweep folders first; then the report's own last table JSON, which keeps every cell's record
# (with per-trial outcomes), so cells whose outputs/ were lost with their machine stay in the study
SOURCES = (
    "outputs/sweeps/pretrained_quick",
    "outputs/sweeps/table1_quick",
    "experiments/pretrained/results/pretrained.json",
    "experiments/table1/results/quick/table1.json",
    # the report's own ablation and grid records (with per-trial outcomes), read back the same way
    "experiments/pretrained/results/ablation.json",
    "experiments/pretrained/results/grid.json",
)
# the 192x256 check of how a negative P1 is read (README): its own sweep folder, then its own archive
HIRES_SOURCES = (
    "outputs/sweeps/pretrained_192x256_quick",
    "experiments/pretrained/results/hires/pretrained.json",
)
# (id, task, method a, method b, supported if diff >= this (points) with p < 0.05, refuted if diff < this)
COMPARISONS = [
    ("P1", "transfer_cube", "vil_effnet_imagenet", "vil_effnet_random", 15.0, 5.0),
    ("P2", "insertion", "vil_effnet_imagenet", "vil_effnet_random", 15.0, 5.0),
    ("P3", "transfer_cube", "vil_effnet_imagenet", "vil_effnet_imagenet_ft", 10.0, 0.0),
]
ZERO_SHOT = ("vil_effnet_imagenet", "all_effnet_imagenet", "vil_effnet_imagenet+arm_removal",
             "vil_effnet_imagenet+plucker")  # fmt: skip
# reported beside the verdicts, no hypothesis: the non-zero-shot upper bound against its zero-shot base,
# and (an addition after the protocol) against the random-init trunk trained on the same multi-view data
UPPER_BOUND = (
    ("U1", "transfer_cube", "vil_effnet_imagenet+multiview", "vil_effnet_imagenet"),
    ("U2", "transfer_cube", "vil_effnet_imagenet+multiview", "vil_effnet_random+multiview"),
)
CORE = ("vil_effnet_imagenet", "vil_effnet_random")  # the core pair (README: Protocol)
SEEDS = (0, 1, 2)  # the protocol's training seeds (README: core pair x 3 seeds)
GRID_SEEDS = (0,)  # the protocol's grid: seed 0
# the study's cells (`vil_effnet*`) in its sweep folders; `kind` of its two archives in results/
PLAN = Plan(methods=CORE, seeds=SEEDS, grid_seeds=GRID_SEEDS, prefix="vil_effnet",
            ablation_kind="pretrained_ablation", grid_kind="pretrained_grid")  # fmt: skip


def verdicts(cells: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for hid, task, a, b, support, refute in COMPARISONS:
        c = compare(cells, task, a, b)
        v = bounded_verdict(c, support, refute)
        row = {"id": hid, "task": task, "a": a, "b": b, **c}
        if c["status"] == "ok" and c["seeds"] != list(SEEDS):  # the protocol's seeds are not all in
            bound = one_sided(cells, task, a, b, support, refute)
            if bound is not None and bound["seeds"] == list(SEEDS) and bound["decided"]:
                # a's cells of every seed decide it alone (a - b <= a's rate); the pairs stay reported
                row["one_sided"] = bound
                v = f"{bound['verdict']}; paired trials of seeds {c['seeds']} only: a − b = {c['diff']:+.1f}"
            else:
                v += f" (provisional: training seeds {c['seeds']} of {list(SEEDS)})"
        out.append({**row, "verdict": v})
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
        measured = {method_of(c) for c in cells if c["status"] == "done" and c["task"] == "transfer_cube"}
        missing = [m for m in ZERO_SHOT if m not in measured]
        # refuted only once every zero-shot combination is measured (overlays: seed 0, and seeds 1-2
        # only where the pre-registered rule asks for them) and none reaches 80 % on both views
        v = (
            "supported"
            if ok
            else ("refuted" if not missing else f"undecided (not run: {', '.join(missing)})")
        )
        if ok and best[2] != list(SEEDS):
            v += f" (provisional: training seeds {best[2]} of {list(SEEDS)})"
        out.append({"id": "P4", "best": best[0], "rates": best[1], "seeds": best[2], "verdict": v})
    for uid, task, a, b in UPPER_BOUND:
        c = compare(cells, task, a, b)
        if c["status"] != "missing":
            out.append({"id": uid, "task": task, "a": a, "b": b, **c,
                        "verdict": "reported, no hypothesis (multi-view data: not zero-shot)"})  # fmt: skip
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


def one_sided(cells: Sequence[dict[str, Any]], task: str, a: str, b: str, support: float,
              refute: float) -> dict[str, Any] | None:  # fmt: skip
    """A comparison's rule read from method a's cells alone. Since b's rate is at least 0, a - b is at
    most a's own pooled shifted rate: a rate below the refutation bound refutes the hypothesis
    whatever b does (`decided`), one below the support bound rules "supported" out. None without
    any cell of a."""
    mine = [x for x in cells if x["status"] == "done" and x["task"] == task and method_of(x) == a]
    if not mine:
        return None
    k = sum(x["eval"][v]["successes"] for x in mine for v in SHIFTED if v in x["eval"])
    n = sum(x["eval"][v]["n"] for x in mine for v in SHIFTED if v in x["eval"])
    rate = 100 * k / n if n else 0.0
    if rate < refute:
        v = f"refuted whatever the control does ({a} {k}/{n} = {rate:.1f} % on the shifted views: a − b ≤ {rate:.1f} < {refute:g})"
    elif rate < support:
        v = f"not supported whatever the control does (a − b ≤ {rate:.1f} < {support:g}); undecided until {b} is run"
    else:
        v = f"pending ({b} not run)"
    return {"status": "one-sided", "rate_a": rate, "a_successes": k, "a_trials": n, "decided": rate < refute,
            "seeds": sorted(x["seed"] for x in mine), "verdict": v}  # fmt: skip


def hires_check(cells: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """P1's rule on the 192x256 cells: paired when the control is there, else `one_sided`."""
    _, task, a, b, support, refute = COMPARISONS[0]
    c = compare(cells, task, a, b)
    if c["status"] == "ok":
        return {"id": "P1@192x256", **c, "verdict": bounded_verdict(c, support, refute)}
    bound = one_sided(cells, task, a, b, support, refute)
    if bound is None:
        return {"id": "P1@192x256", "status": "missing", "verdict": "pending (missing)"}
    return {"id": "P1@192x256", **bound}


def write_hires(sources: Sequence[str], out: Path) -> dict[str, Any] | None:
    """results/hires/: the 192x256 cells' table (its JSON is their archive) and the check's verdict."""
    srcs = [Path(d) for d in sources if Path(d).exists()]
    if not srcs:
        return None
    out.mkdir(parents=True, exist_ok=True)
    build_table(srcs, out, layout="pretrained")
    check = hires_check(load_cells(srcs))
    atomic_write_json(out / "check.json", check, indent=1)
    atomic_write_text(out / "check.md", f"# The 192x256 check (README: how a null result is read)\n\n"
                      f"{check['id']}: **{check['verdict']}**\n")  # fmt: skip
    return check


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.pretrained.report", description=__doc__.splitlines()[0]
    )
    ap.add_argument("sweep_dir", nargs="*", default=list(SOURCES))
    ap.add_argument("--out", default=str(HERE / "results"))
    a = ap.parse_args(argv)
    srcs = [Path(d) for d in a.sweep_dir if Path(d).exists()]
    if not srcs:
        raise SystemExit(f"none of {a.sweep_dir} exists: run `make pretrained` (or its sweep) first")
    out = Path(a.out)
    archives: dict[str, list[dict[tuple, dict]]] = {PLAN.ablation_kind: [], PLAN.grid_kind: []}
    dirs = []
    for p in srcs:  # the report's own ablation / grid archives apart; the rest are cell sources
        kind, recs = archived(p, PLAN)
        if kind is None:
            dirs.append(p)
        else:
            archives[kind].append(recs)
    if dirs:
        build_table(dirs, out, layout="pretrained")
        rows = verdicts(load_cells(dirs))
        atomic_write_json(out / "verdicts.json", rows, indent=1)
        atomic_write_text(out / "verdicts.md", to_markdown(rows))
        print(to_markdown(rows))
    else:
        print("no cell source given: pretrained.* and verdicts.* left as they are")
    live = [d for d in dirs if d.is_dir()]
    write_ablation(merge(live_ablation(live, PLAN), archives[PLAN.ablation_kind]), out, PLAN)
    write_grid(merge(live_grids(live, PLAN), archives[PLAN.grid_kind]), out, PLAN)
    print((out / "ablation.md").read_text())
    print((out / "grid.md").read_text())
    if (check := write_hires(HIRES_SOURCES, out / "hires")) is not None:
        print(f"192x256: {check['verdict']}")


if __name__ == "__main__":
    main()
