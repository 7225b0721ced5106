"""Diffusion Policy's quick budget, read off the DP budget sweep by the rule fixed before its cells ran
(conf/sweep/dp_budget.yaml): DP trained at each candidate step count (lr 1e-3), evaluated on the
training view only with evaluation seeds 5000-5019 (never Table I's 1000-1049); the budget with the
highest training-view success summed over both tasks wins, ties go to fewer steps.

    python -m vil.sweep -m +sweep=dp_budget hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1
    python -m experiments.table1.dp_budget        # -> experiments/table1/results/dp_budget.{md,json,png}

The chosen budget is then written into `quick_budget` of conf/policy/diffusion.yaml by hand (the
report prints the lines), so a config change stays a reviewed commit. The JSON keeps every cell's
record, so the report regenerates after the sweep folder is gone.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from vil.cells.cell import train_seconds

HERE = Path(__file__).parent
OUT = HERE / "results" / "dp_budget"
TASKS = ("transfer_cube", "insertion")


def records(sweep_dir: Path) -> list[dict[str, Any]]:
    """One record per done DP cell of the sweep: its budget, training-view success and cost."""
    from vil.table import load_cells_and_aside

    kept, aside = load_cells_and_aside(sweep_dir)
    out = []
    for c in kept + aside:  # every candidate budget is its own recipe: none is set aside here
        e = (c.get("eval") or {}).get("same")
        if c.get("status") != "done" or c.get("experiment") != "dp" or not e:
            continue
        out.append({
            "task": c["task"], "seed": c["seed"], "max_steps": int(c["max_steps"]), "lr": c.get("lr"),
            "successes": int(e["successes"]), "n": int(e["n"]), "seeds": e.get("seeds"),
            "stage_rates": e.get("stage_rates"), "mean_max_reward": e.get("mean_max_reward"),
            "train_hours": train_seconds(c.get("train") or {}) / 3600,
            "wall_hours": (c.get("wall_seconds") or 0) / 3600, "precision": c.get("precision"),
        })  # fmt: skip
    return sorted(out, key=lambda r: (r["max_steps"], TASKS.index(r["task"]) if r["task"] in TASKS else 9))


def choose(recs: list[dict[str, Any]]) -> dict[str, Any]:
    """The rule: the most training-view successes summed over both tasks, ties to fewer steps. Only
    budgets with a cell of every task take part (a half-run sweep decides nothing)."""
    by_budget: dict[tuple, dict[str, dict]] = {}
    for r in recs:
        by_budget.setdefault((r["max_steps"], r["lr"]), {})[r["task"]] = r
    complete = {b: t for b, t in by_budget.items() if all(k in t for k in TASKS)}
    missing = sorted(f"{b[0]} steps: {[k for k in TASKS if k not in t]}" for b, t in by_budget.items()
                     if b not in complete)  # fmt: skip
    if not complete:
        return {"status": "incomplete", "missing": missing}
    score = {b: sum(t[k]["successes"] for k in TASKS) for b, t in complete.items()}
    best = min(complete, key=lambda b: (-score[b], b[0]))
    return {
        "status": "chosen" if not missing else "incomplete",
        "max_steps": best[0], "lr": best[1], "successes": score[best],
        "n": sum(complete[best][k]["n"] for k in TASKS),
        "scores": {str(b[0]): score[b] for b in sorted(complete)}, "missing": missing,
    }  # fmt: skip


def markdown(recs: list[dict[str, Any]], pick: dict[str, Any]) -> str:
    from vil.evaluate.metrics import wilson

    lines = [
        "# Diffusion Policy's quick budget (rule: conf/sweep/dp_budget.yaml)", "",
        "DP at each candidate budget, training view only, 20 trials on evaluation seeds 5000-5019 "
        "(disjoint from Table I's 1000-1049), seed 0, quick preset (96x128, frozen random-init ResNet18).", "",
        "| steps | lr | task | training-view success | Wilson 95 % | stage rates | training (h) | cell wall (h) |",
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in recs:
        lo, hi = wilson(r["successes"], r["n"])
        stages = ", ".join(f"{k}: {100 * v:.0f} %" for k, v in (r["stage_rates"] or {}).items())
        lines.append(f"| {r['max_steps']} | {r['lr']:g} | {r['task']} | {r['successes']}/{r['n']} | "
                     f"[{100 * lo:.0f}, {100 * hi:.0f}] | {stages} | {r['train_hours']:.2f} | {r['wall_hours']:.2f} |")  # fmt: skip
    lines.append("")
    if pick["status"] == "chosen":
        lines += [f"**Chosen: {pick['max_steps']} steps at lr {pick['lr']:g}** ({pick['successes']}/{pick['n']} "
                  f"training-view successes over both tasks; per budget: {pick['scores']}). In "
                  "conf/policy/diffusion.yaml:", "", "    quick_budget:", f"      max_steps: {pick['max_steps']}",
                  f"      lr: {pick['lr']:g}"]  # fmt: skip
    else:
        lines.append(f"**Not decided yet**: cells missing ({'; '.join(pick['missing'])})."
                     + (f" Complete budgets so far: {pick['scores']}." if pick.get("scores") else ""))  # fmt: skip
    return "\n".join(lines) + "\n"


def plot(recs: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vil.evaluate.metrics import wilson

    fig, ax = plt.subplots(figsize=(6, 3.2))
    steps = sorted({r["max_steps"] for r in recs})
    for i, task in enumerate(TASKS):
        mine = {r["max_steps"]: r for r in recs if r["task"] == task}
        xs = [s for s in steps if s in mine]
        ci = [wilson(mine[s]["successes"], mine[s]["n"]) for s in xs]
        ys = [100 * mine[s]["successes"] / mine[s]["n"] for s in xs]
        err = [[y - 100 * lo for y, (lo, _) in zip(ys, ci, strict=True)],
               [100 * hi - y for y, (_, hi) in zip(ys, ci, strict=True)]]  # fmt: skip
        ax.errorbar(
            [steps.index(s) + (i - 0.5) * 0.2 for s in xs], ys, yerr=err, fmt="o-", capsize=3, label=task
        )
    ax.set_xticks(range(len(steps)), [str(s) for s in steps])
    ax.set_xlabel("training steps (lr 1e-3)")
    ax.set_ylabel("training-view success (%)")
    ax.set_ylim(-5, 105)
    ax.set_title("DP budget: training view, eval seeds 5000-5019 (Wilson 95 %)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict[str, Any]:
    from vil.core.config import compose
    from vil.core.io import atomic_write_json, atomic_write_text

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep_dir", nargs="?", type=Path, help="default: the dp_budget sweep's own folder")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    sweep = a.sweep_dir or Path(str(compose("train", ["+sweep=dp_budget"], with_hydra=True).hydra.sweep.dir))
    recs = records(sweep) if sweep.exists() else []
    archive = a.out.with_suffix(".json")
    if not recs and archive.exists():  # the sweep folder is gone: the report's own record
        recs = json.loads(archive.read_text())["cells"]
        print(f"no DP cells in {sweep}; read {len(recs)} from {archive}")
    pick = choose(recs)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(archive, {"rule": "most training-view successes over both tasks; ties to fewer steps",
                                "choice": pick, "cells": recs}, indent=1)  # fmt: skip
    atomic_write_text(a.out.with_suffix(".md"), markdown(recs, pick))
    if recs:
        plot(recs, a.out.with_suffix(".png"))
    print(markdown(recs, pick))
    return pick


if __name__ == "__main__":
    main()
