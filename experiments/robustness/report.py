"""`python -m experiments.robustness.report [SWEEP ...] [--out DIR]`: the robustness study's results.

A pure function of sweep folders and table JSONs (default: the robustness sweep, for the baselines'
cells already trained there the Table I sweep of the same preset, then archive/robustness_cells.json,
the cells trained before on machines whose folders are gone; `--update-archive` writes the merged
cells back there). Writes into `--out`
(default experiments/robustness/results/):
- robustness.md / .csv / .tex / .json / .png: every method (`act`, `vil`, `act+<mechanism>`) x
  same / symmetric / novel, mean ± std over training seeds, Wilson 95 % interval of pooled trials
  (vil.table's robustness layout);
- grid.png / grid.json: the pooled success-vs-azimuth curves of the methods whose cells were
  evaluated on the viewpoint grid (`sweep.conditions=[same,symmetric,novel,grid]`);
- ablation.json (and a section of verdicts.md, one table per task): cells also evaluated with their
  exocentric features replaced by the training mean (`python -m vil.eval run_dir=<cell> ablate=[exocentric]`), beside the
  same cells' plain figures: does the policy use the exocentric camera at all?
- costs.md / costs.json: what each method's cells really cost on the machine that trained them
  (training samples/s, feature set-up and wall time per cell: medians and ranges over cells, and the
  samples/s ratio to `act`'s cells of the same task); `make bench` reports the same beside its
  synthetic figures;
- verdicts.md / verdicts.json: the pre-registered hypotheses R1-R6 of README.md (and R7-R13,
  added later; R7-R9 also read `<out>/invariance.json` from experiments.robustness.invariance) answered
  from the pooled cube trials (R11-R13: insertion's), each `supported`, `refuted`, `neither` (between the two thresholds) or
  `not measured`, and `provisional` while a cell has fewer than the protocol's 60 trials.

The thresholds are the README's, written for 60 trials (3 seeds x 20) and applied here as fractions
of the trials present, so a one-seed reading uses the same rule on 20 trials. Pooling, grid curves,
costs, ablation counts and the archive are library code (`vil.report.pooled`); this file holds the
study's hypotheses.
"""

from __future__ import annotations

import argparse
import functools
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vil.report.pooled import (
    SHIFTED,
    ablation_counts,
    ablation_counts_markdown,
    best_mechanisms,
    cell_costs,
    costs_markdown,
    grid_curves,
    pooled,
    shifted_mean,
    update_archive,
)
from vil.table import build_table, load_cells, method_of, table_layout

DEFAULT_SWEEPS = ("outputs/sweeps/robustness_quick", "outputs/sweeps/table1_quick")
# every cell measured so far (and its ablation rows), kept because the sweep folders of the machines
# that trained them are gone; a fresh clone's report starts from it (`--update-archive` refreshes it)
ARCHIVE = Path(__file__).parent / "archive" / "robustness_cells.json"
PROTOCOL_TRIALS = 60  # 3 training seeds x 20 trials per view
# every mechanism row of the study's table (conf/sweep/robustness.yaml) but three: multiview sees more
# views; view_stable_objects is view_stable pixel for pixel on the cube (one object); hires is a
# variable (image size, R13), not a mechanism of the issue
NOT_ZERO_SHOT = ("act+multiview", "act+view_stable_objects", "act+hires")
ZERO_SHOT = tuple(
    m for m in table_layout("robustness").rows if m.startswith("act+") and m not in NOT_ZERO_SHOT
)
DIVERSITY = (
    "act+multiview",
    "act+pretrain",
    "act+pretrain_wide",
    "act+pretrain_appearance",
    "act+pretrain_wide_appearance",
)  # R2: view diversity in training
NO_DIVERSITY = ("act+augment", "act+plucker", "act+view_stable")


def _k(n: float) -> float:
    """A threshold written as k of 60 trials, as a fraction (rounded like the rates, so that 2 of 20
    meets a threshold of 6 of 60 exactly)."""
    return round(n / PROTOCOL_TRIALS, 9)


# pretraining variants added after the pre-registration: hypothesis, mechanism (its trunk's name in
# results/invariance.json is the stem of the file its config reads)
PRETRAIN_VARIANTS = (
    ("R7", "pretrain_wide"),
    ("R8", "pretrain_appearance"),
    ("R9", "pretrain_wide_appearance"),
)


@functools.cache
def trunk_name(mechanism: str) -> str:
    from vil.training.trunk_pretraining import trunk_file

    return trunk_file(mechanism).stem


def verdicts(
    p: Mapping[str, Mapping[str, Mapping[str, Any]]],
    invariance: Mapping[str, Any] | None = None,
    p_insertion: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> list[dict[str, Any]]:
    """The README's hypotheses R1-R6 and R10 against pooled cube results `p` (see `pooled`), R7-R9
    (added later) against `p` and the invariance diagnostic's results (`results/invariance.json`),
    and R11-R13 against pooled insertion results `p_insertion`."""

    def has(*methods: str) -> bool:
        return all(all(s in p.get(m, {}) for s in SHIFTED) for m in methods)

    def rate(m: str, view: str) -> float:
        return round(p[m][view]["rate"], 9)

    def gain(m: str, view: str) -> float:
        return round(rate(m, view) - rate("act", view), 9)

    def few(*methods: str) -> bool:
        return any(p[m][s]["trials"] < PROTOCOL_TRIALS for m in methods for s in SHIFTED if s in p.get(m, {}))

    def pct(x: float) -> str:
        return f"{100 * x:+.0f} pp"

    out: list[dict[str, Any]] = []

    def add(key: str, verdict: str, evidence: str, methods: Sequence[str]) -> None:
        out.append({"hypothesis": key, "verdict": verdict, "evidence": evidence,
                    "provisional": verdict != "not measured" and few(*methods)})  # fmt: skip

    # R1: no zero-shot mechanism keeps >= 48/60 on both shifted views
    measured = [m for m in ZERO_SHOT if has(m)]
    if not measured:
        add("R1", "not measured", "no zero-shot mechanism measured", [])
    else:
        best = max(measured, key=lambda m: min(rate(m, s) for s in SHIFTED))
        worst_view = min(rate(best, s) for s in SHIFTED)
        ok = worst_view >= _k(48)
        add("R1", "refuted" if ok else ("supported" if len(measured) == len(ZERO_SHOT) else "supported so far"),
            f"best worse-of-two-views: {best} {100 * worst_view:.0f} % (threshold 80 %); "
            f"{len(measured)} of {len(ZERO_SHOT)} zero-shot mechanisms measured", measured)  # fmt: skip
    # R2: view diversity (multiview, pretrain) beats augment / plucker / view_stable
    div, nodiv = [m for m in DIVERSITY if has(m)], [m for m in NO_DIVERSITY if has(m)]
    if not div or not nodiv:
        add("R2", "not measured", f"needs one of {DIVERSITY} and one of {NO_DIVERSITY}", div + nodiv)
    else:
        best = max(div + nodiv, key=lambda m: shifted_mean(p, m))
        # the rule refutes only when a no-diversity mechanism is best; "supported" also needs every
        # diversity mechanism measured to beat every no-diversity one, else only some of them carry it
        below = [m for m in div if shifted_mean(p, m) <= max(shifted_mean(p, n) for n in nodiv)]
        verdict = (
            "refuted"
            if best not in div
            else ("supported" if not below else f"partly: not {', '.join(below)}")
        )
        add("R2", verdict,
            "mean of symmetric + novel: " + ", ".join(f"{m} {100 * shifted_mean(p, m):.0f} %" for m in div + nodiv),
            div + nodiv)  # fmt: skip
    # R3: augment gains >= +6/60 on symmetric, stays <= 10/60 on novel; refuted by novel >= 20/60
    if not has("act", "act+augment"):
        add("R3", "not measured", "needs act and act+augment", [])
    else:
        g, nov = gain("act+augment", "symmetric"), rate("act+augment", "novel")
        v = "refuted" if nov >= _k(20) else ("supported" if g >= _k(6) and nov <= _k(10) else "neither")
        add("R3", v, f"symmetric gain over act {pct(g)} (>= +10 pp), novel {100 * nov:.0f} % (<= 17 %; "
            "refuted at >= 33 %)", ["act", "act+augment"])  # fmt: skip
    # R4: plucker gains <= 6/60 on each shifted view; refuted by >= +12/60 on either
    if not has("act", "act+plucker"):
        add("R4", "not measured", "needs act and act+plucker", [])
    else:
        gs = {s: gain("act+plucker", s) for s in SHIFTED}
        v = (
            "refuted"
            if max(gs.values()) >= _k(12)
            else ("supported" if max(gs.values()) <= _k(6) else "neither")
        )
        add("R4", v, ", ".join(f"{s} gain {pct(x)}" for s, x in gs.items()) + " (supported <= +10 pp, "
            "refuted >= +20 pp)", ["act", "act+plucker"])  # fmt: skip
    # R5: view_stable beats act on symmetric by >= 6/60 but not on novel; refuted if no symmetric gain
    if not has("act", "act+view_stable"):
        add("R5", "not measured", "needs act and act+view_stable", [])
    else:
        gs, gn = gain("act+view_stable", "symmetric"), gain("act+view_stable", "novel")
        v = "refuted" if gs <= 0 else ("supported" if gs >= _k(6) and gn < _k(6) else "neither")
        add("R5", v, f"symmetric gain {pct(gs)} (>= +10 pp), novel gain {pct(gn)} (< +10 pp)",
            ["act", "act+view_stable"])  # fmt: skip
    # R6: multiview >= 30/60 on both shifted views; refuted below 30/60 on either
    if not has("act+multiview"):
        add("R6", "not measured", "needs act+multiview", [])
    else:
        low = min(rate("act+multiview", s) for s in SHIFTED)
        add("R6", "supported" if low >= _k(30) else "refuted",
            ", ".join(f"{s} {100 * rate('act+multiview', s):.0f} %" for s in SHIFTED) + " (both >= 50 %)",
            ["act+multiview"])  # fmt: skip

    # R7 (10x the states), R8 (appearance per camera) and R9 (both): the variant's trunk retrieves unseen states
    # from in-range cameras at >= 10 % pooled top-1, and its policy beats act+pretrain on symmetric +
    # novel successes; refuted by < 5 % retrieval or by no policy gain
    def shifted(m: str) -> tuple[int, int]:  # successes, trials over symmetric + novel
        return sum(p[m][s]["successes"] for s in SHIFTED), sum(p[m][s]["trials"] for s in SHIFTED)

    def shifted_gain(base: str, m: str) -> tuple[tuple[int, int], tuple[int, int], float]:
        """`base`'s and `m`'s (successes, trials) over symmetric + novel and m's rate minus base's."""
        (k0, n0), (k1, n1) = shifted(base), shifted(m)
        return (k0, n0), (k1, n1), round(k1 / n1 - k0 / n0, 9)

    for key, mech in PRETRAIN_VARIANTS:
        weights = trunk_name(mech)
        row = ((invariance or {}).get("results") or {}).get(f"{weights}/pooled")
        m = f"act+{mech}"
        if row is None:
            add(key, "not measured", f"needs {weights} in results/invariance.json "
                "(python -m experiments.robustness.invariance)", [])  # fmt: skip
            continue
        top1 = row["in_range"]["retrieval_top1"]
        policy = has("act+pretrain", m)
        if policy:
            (k0, n0), (k1, n1) = shifted("act+pretrain"), shifted(m)
        more = policy and k1 / n1 > k0 / n0
        if top1 < 0.05 or (policy and not more):
            v = "refuted"
        elif top1 >= 0.10 and policy and more:
            v = "supported"
        else:
            v = "neither" if policy else "not measured (policy)"
        ev = f"pooled in-range retrieval on unseen states {100 * top1:.0f} % (>= 10 %; refuted < 5 %)"
        ev += (f", shifted successes act+pretrain {k0}/{n0}, {m} {k1}/{n1}" if policy
               else f"; {m} not trained yet")  # fmt: skip
        add(key, v, ev, [m] if policy else [])
    # R10 (registered after the others, before arm_removal's first cell finished): arm removal gains
    # >= +12/60 over act on both shifted views; refuted below +6/60 on either
    if not has("act", "act+arm_removal"):
        add("R10", "not measured", "needs act and act+arm_removal", [])
    else:
        gs = {s: gain("act+arm_removal", s) for s in SHIFTED}
        low = min(gs.values())
        v = "refuted" if low < _k(6) else ("supported" if low >= _k(12) else "neither")
        add("R10", v, ", ".join(f"{s} gain {pct(x)}" for s, x in gs.items()) + " (supported >= +20 pp "
            "on both, refuted < +10 pp on either)", ["act", "act+arm_removal"])  # fmt: skip
    # R11 (registered before its first cell, on insertion): one colour per object beats view_stable's
    # one object channel by >= +12/120 successes over both shifted views; refuted if it does not beat it
    p = p_insertion or {}  # has / few / shifted read `p`: insertion's from here on (R11-R13 come last)
    pair = ("act+view_stable", "act+view_stable_objects")
    if not has(*pair):
        add("R11", "not measured", "needs act+view_stable and act+view_stable_objects on insertion", [])
    else:
        (k0, n0), (k1, n1), g = shifted_gain(*pair)
        v = "refuted" if g <= 0 else ("supported" if g >= round(12 / 120, 9) else "neither")
        ev = (f"insertion, symmetric + novel successes: act+view_stable {k0}/{n0}, act+view_stable_objects "
              f"{k1}/{n1} ({pct(g)}; supported >= +10 pp, refuted <= 0)")  # fmt: skip
        if has("act"):
            ka, na = shifted("act")
            ev += f"; act {ka}/{na}"
        add("R11", v, ev, list(pair))
    # R12 (registered before its first insertion cell finished): multi-view demonstrations gain
    # >= +24/120 successes over act on insertion's two shifted views; refuted below +12/120.
    # R13 (registered before its first cell): 192x256 images, the same bars
    for key, m in (("R12", "act+multiview"), ("R13", "act+hires")):
        if not has("act", m):
            add(key, "not measured", f"needs act and {m} on insertion", [])
            continue
        (ka, na), (km, nm), g = shifted_gain("act", m)
        v = "refuted" if g < round(12 / 120, 9) else ("supported" if g >= round(24 / 120, 9) else "neither")
        add(key, v, f"insertion, symmetric + novel successes: act {ka}/{na}, {m} {km}/{nm} "
            f"({pct(g)}; supported >= +20 pp, refuted < +10 pp)", ["act", m])  # fmt: skip
    return out


def _verdicts_md(
    vs: Sequence[Mapping[str, Any]],
    p: Mapping[str, Any],
    two: Sequence[str],
    grid: Mapping,
    ablation: Sequence[Mapping[str, Any]] = (),
    p_insertion: Mapping[str, Any] | None = None,
) -> str:
    lines = ["# Robustness: the pre-registered hypotheses, answered", "",
             "Rules and thresholds: `README.md` (written before any mechanism ran). Pooled cube trials; "
             "thresholds written for 60 trials are applied as fractions. *Provisional*: fewer than 60 "
             "trials behind a figure (fewer than 3 training seeds).", "",
             "| hypothesis | verdict | evidence |", "|---|---|---|"]  # fmt: skip
    for v in vs:
        tag = f"{v['verdict']}" + (" (provisional)" if v["provisional"] else "")
        lines.append(f"| {v['hypothesis']} | {tag} | {v['evidence']} |")

    def table(task: str, pt: Mapping[str, Any]) -> list[str]:
        head = [
            "",
            f"## Pooled {task} trials",
            "",
            "| method | same | symmetric | novel |",
            "|---|---|---|---|",
        ]
        for m, views in pt.items():
            cells = [f"{views[s]['successes']}/{views[s]['trials']}" if s in views else "—"
                     for s in ("same", *SHIFTED)]  # fmt: skip
            head.append(f"| `{m}` | " + " | ".join(cells) + " |")
        return head

    lines += table("cube", p)
    lines += [
        "",
        f"Best two mechanisms on the cube by mean of symmetric + novel: {', '.join(two) or 'none'}.",
    ]
    for m in two:
        if m in grid:
            s = grid[m][0]
            side = lambda v: "never (within the grid)" if v is None else f"{v:+g} deg"  # noqa: E731
            lines.append(f"- `{m}` grid: AUC {s.get('auc', float('nan')):.2f}, azimuth offset where pooled "
                         f"success first falls below 50 %: {side(s['first_below_negative'])} / "
                         f"{side(s['first_below_positive'])}")  # fmt: skip
        else:
            lines.append(
                f"- `{m}`: not evaluated on the grid yet: `python -m vil.sweep -m +sweep=robustness "
                f"mechanism={m.split('+', 1)[1]} seed=0,1,2 'sweep.conditions=[same,symmetric,novel,grid]'`"
            )
    if p_insertion:
        lines += table("insertion", p_insertion)
    lines += ablation_counts_markdown(ablation)
    return "\n".join(lines) + "\n"


def report(sweeps: Sequence[str | Path], out: str | Path) -> dict[str, Any]:
    from vil.core.io import atomic_write_text as _atomic
    from vil.core.plots import plot_grid

    dirs = [Path(d) for d in sweeps if Path(d).is_dir() or (Path(d).suffix == ".json" and Path(d).is_file())]
    if not dirs:
        raise FileNotFoundError(
            f"none of the sweep folders {[str(d) for d in sweeps]} exists; run "
            "`python -m vil.sweep -m +sweep=robustness` first"
        )
    out = Path(out)
    table = build_table(dirs, out, layout="robustness")
    cells = [c for c in load_cells(dirs) if method_of(c) in {r["method"] for r in table["rows"]}]
    p = pooled(table["rows"])
    inv_file = out / "invariance.json"  # python -m experiments.robustness.invariance writes it there
    p_ins = pooled(table["rows"], "insertion")
    vs = verdicts(p, json.loads(inv_file.read_text()) if inv_file.exists() else None, p_ins)
    two = best_mechanisms(p, 2)  # the grid's subjects
    grid = grid_curves(cells)
    if grid:
        plot_grid({m: grid[m] for m in grid}, out / "grid.png")
        _atomic(out / "grid.json", json.dumps({m: {"summary": s, "points": pts} for m, (s, pts) in grid.items()},
                                              indent=1))  # fmt: skip
    abl = ablation_counts(dirs)
    _atomic(out / "ablation.json", json.dumps(abl, indent=1))
    costs = cell_costs(cells)
    _atomic(out / "costs.json", json.dumps(costs, indent=1))
    _atomic(out / "costs.md", costs_markdown(costs))
    _atomic(out / "verdicts.md", _verdicts_md(vs, p, two, grid, abl, p_ins))
    _atomic(out / "verdicts.json", json.dumps({"verdicts": vs, "pooled": p, "pooled_insertion": p_ins,
                                               "best_two": two}, indent=1))  # fmt: skip
    return {"table": table, "verdicts": vs, "pooled": p, "pooled_insertion": p_ins, "best_two": two,
            "grid": grid, "ablation": abl, "costs": costs, "out": str(out)}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.robustness.report", description=__doc__.splitlines()[0]
    )
    ap.add_argument("sweeps", nargs="*", default=[*DEFAULT_SWEEPS, str(ARCHIVE)],
                    help="sweep folders or table JSONs, merged; earlier ones win for a cell found twice "
                         "(default: this machine's sweeps, then the archive of the cells trained before)")  # fmt: skip
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--update-archive", action="store_true",
                    help=f"write the merged cells and ablation rows to {ARCHIVE.name} (+ .ablation.json), so that "
                         "cells of this machine's sweeps outlive it")  # fmt: skip
    a = ap.parse_args(argv)
    res = report(a.sweeps, a.out)
    if a.update_archive:
        update_archive(Path(res["out"], "robustness.json"), Path(res["out"], "ablation.json"), ARCHIVE)
    print(Path(res["out"], "verdicts.md").read_text())


if __name__ == "__main__":
    main()
