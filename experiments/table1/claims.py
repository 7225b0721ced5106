"""The pre-registered claims C1-C7 of experiments/table1/README.md read off a Table I JSON by rule.

    python -m experiments.table1.claims      # -> experiments/table1/results/quick/claims.{md,json}
    python -m experiments.table1.claims results/quick/table1.json --before results/quick/archive/table1_quick_seed0.json

Each claim's "supported if" / "contradicted if" of the README, written as a rule on the pooled success
rates (%, all trials of a row) and pooled Wilson 95 % intervals. The rules were fixed on 2026-12-18,
before any seed-1/2 cell of an ACT method had finished; the words they make exact are named in RULES.
A claim whose contradiction rule holds reads `contradicted` even where its support rule holds too
(both are shown); neither: `undecided`; a row it needs is absent: `not measured`.

`--before` reads a second table the same way (default: the one-seed table as it was committed before
seeds 1-2, `results/quick/archive/table1_quick_seed0.json`), and the report says which verdicts moved.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).parent
RESULTS = HERE / "results" / "quick"
NEAR_ZERO = 10.0  # "near 0 %": a pooled rate at or below 10 %
NO_ASYMMETRY = 10.0  # C4 "no asymmetry": symmetric and novel within 10 points
ACT_VARIANTS = ("act", "act_res18_res50", "act_res_vit", "act_all_swin", "vil", "act_ego_only")
SHIFTED = ("symmetric", "novel")
TASKS = ("transfer_cube", "insertion")
# claims read on one task only: C1's 80 % and C6's 83.3 % are the cube's; C7 sets insertion against the cube
SCOPE = {"C1": ("transfer_cube",), "C6": ("transfer_cube",), "C7": ("insertion",)}
RULES = {
    "C1": "supported: every ACT variant ≥ 80 % on the cube's training view; contradicted: any method "
          "(DP included) below 50 % there",
    "C2": "supported: act ≤ 30 % on both shifted views; contradicted: act ≥ 50 % on either",
    "C3": "supported: vil and act_all_swin ≥ 60 % on both shifted views, each Wilson interval above act's; "
          f"contradicted: vil ≤ act on a shifted view, or vil ≤ {NEAR_ZERO:.0f} % ('near 0') on both",
    "C4": "supported: act_res_vit's symmetric interval above its novel one; contradicted: the two within "
          f"{NO_ASYMMETRY:.0f} points ('no asymmetry')",
    "C5": "supported: act_res18_res50 within 25 points of act on both shifted views; contradicted: "
          "act_res18_res50 ≥ vil on both",
    "C6": f"supported: act_ego_only ≥ 60 % on the training view; contradicted: ≤ {NEAR_ZERO:.0f} %",
    "C7": "supported: insertion's training-view rate below the cube's on average over the methods, and "
          "vil ≥ act on insertion's shifted views; contradicted: act's interval above vil's on a shifted "
          "insertion view (the ordering reversed)",
}  # fmt: skip


def rates(table: dict[str, Any]) -> dict[tuple[str, str, str], dict[str, float]]:
    """(task, method, view) -> pooled rate (%), Wilson interval and trials of every measured row."""
    out = {}
    for r in table["rows"]:
        if r.get("status") == "ok" and r.get("trials"):
            lo, hi = r["wilson95"]
            out[(r["task"], r["method"], r["view"])] = {
                "rate": 100.0 * r["successes"] / r["trials"], "lo": lo, "hi": hi, "n": r["trials"],
                "seeds": r.get("seeds"),
            }  # fmt: skip
    return out


class _Missing(KeyError):
    pass


def _reader(table_rates, read: set) -> Callable[[str, str, str], dict[str, float]]:
    """`get(task, method, view)`; every row it returns is added to `read`."""

    def get(task: str, method: str, view: str) -> dict[str, float]:
        if (task, method, view) not in table_rates:
            raise _Missing(f"{method} / {task} / {view}")
        read.add((task, method, view))
        return table_rates[(task, method, view)]

    return get


def _rules(get, task: str, methods: dict[str, list[str]]) -> dict[str, Callable[[], tuple[bool, bool, str]]]:
    """claim -> its rule on `task`: () -> (support rule holds, contradiction rule holds, the numbers it
    read); `methods`: task -> the methods with a training-view row there."""

    def pct(m: str, v: str) -> str:
        return f"{m} {v} {get(task, m, v)['rate']:.0f}"

    def c1():
        same = {m: get(task, m, "same")["rate"] for m in methods[task]}
        act_ok = all(get(task, m, "same")["rate"] >= 80 for m in ACT_VARIANTS)
        return act_ok, min(same.values()) < 50, ", ".join(f"{m} {r:.0f}" for m, r in same.items())

    def c2():
        s, n = (get(task, "act", v)["rate"] for v in SHIFTED)
        return s <= 30 and n <= 30, s >= 50 or n >= 50, f"{pct('act', 'symmetric')}, {pct('act', 'novel')}"

    def c3():
        sup = all(get(task, m, v)["rate"] >= 60 and get(task, m, v)["lo"] > get(task, "act", v)["hi"]
                  for m in ("vil", "act_all_swin") for v in SHIFTED)  # fmt: skip
        vil = [get(task, "vil", v)["rate"] for v in SHIFTED]
        con = (
            any(get(task, "vil", v)["rate"] <= get(task, "act", v)["rate"] for v in SHIFTED)
            or max(vil) <= NEAR_ZERO
        )
        nums = [pct(m, v) for m in ("vil", "act_all_swin", "act") for v in SHIFTED]
        return sup, con, ", ".join(nums)

    def c4():
        s, n = get(task, "act_res_vit", "symmetric"), get(task, "act_res_vit", "novel")
        return s["lo"] > n["hi"], abs(s["rate"] - n["rate"]) < NO_ASYMMETRY, \
            f"{pct('act_res_vit', 'symmetric')}, {pct('act_res_vit', 'novel')}"  # fmt: skip

    def c5():
        r, a, v = ({x: get(task, m, x)["rate"] for x in SHIFTED} for m in ("act_res18_res50", "act", "vil"))
        return all(abs(r[x] - a[x]) <= 25 for x in SHIFTED), all(r[x] >= v[x] for x in SHIFTED), \
            ", ".join(pct(m, x) for m in ("act_res18_res50", "act", "vil") for x in SHIFTED)  # fmt: skip

    def c6():
        e = get(task, "act_ego_only", "same")["rate"]
        return e >= 60, e <= NEAR_ZERO, pct("act_ego_only", "same")

    def c7():
        both = [m for m in methods["insertion"] if m in methods["transfer_cube"]]
        ins = sum(get("insertion", m, "same")["rate"] for m in both) / len(both)
        cube = sum(get("transfer_cube", m, "same")["rate"] for m in both) / len(both)
        ordered = all(get(task, "vil", v)["rate"] >= get(task, "act", v)["rate"] for v in SHIFTED)
        reversed_ = any(get(task, "act", v)["lo"] > get(task, "vil", v)["hi"] for v in SHIFTED)
        nums = f"training view, mean over methods: insertion {ins:.0f}, cube {cube:.0f}; " + ", ".join(
            pct(m, v) for m in ("vil", "act") for v in SHIFTED
        )
        return ins < cube and ordered, reversed_, nums

    return {"C1": c1, "C2": c2, "C3": c3, "C4": c4, "C5": c5, "C6": c6, "C7": c7}


def _verdict(sup: bool | None, con: bool | None) -> str:
    if sup is None:
        return "not measured"
    return "contradicted" if con else "supported" if sup else "undecided"


def read_claims(table: dict[str, Any]) -> list[dict[str, Any]]:
    """One verdict per claim and task (C1, C6: the cube; C7: insertion against the cube)."""
    table_rates = rates(table)
    read: set = set()  # the rows the current claim's rules read: their seeds are the claim's
    get = _reader(table_rates, read)
    out = []
    methods = {t: sorted({m for (t2, m, v) in table_rates if t2 == t and v == "same"}) for t in TASKS}
    for task in TASKS:
        for claim, rule in _rules(get, task, methods).items():
            if task not in SCOPE.get(claim, TASKS):
                continue
            read.clear()
            try:
                sup, con, nums = rule()
            except _Missing as e:
                sup, con, nums = None, None, str(e).strip("'")
            verdict = _verdict(sup, con)
            by_method: dict[str, set] = {}
            for k in read:
                by_method.setdefault(k[1], set()).update(table_rates[k]["seeds"] or [])
            seeds = sorted(set().union(*by_method.values()))
            out.append({"claim": claim, "task": task, "verdict": verdict, "support_rule": sup,
                        "contradiction_rule": con, "numbers": nums, "seeds": seeds,
                        "seeds_by_method": {m: sorted(v) for m, v in sorted(by_method.items())}})  # fmt: skip
    return out


def _seeds_text(c: dict[str, Any]) -> str:
    """The training seeds a verdict read: one list where every method it read has the same, else per
    method (so a verdict that leans on a one-seed row says so)."""
    per = c.get("seeds_by_method") or {}
    if len({tuple(v) for v in per.values()}) <= 1:
        return str(c["seeds"])
    return "; ".join(f"{m} {v}" for m, v in per.items())


def report(after: dict[str, Any], before: dict[str, Any] | None) -> tuple[str, dict[str, Any]]:
    now = read_claims(after)
    then = {(c["claim"], c["task"]): c for c in read_claims(before)} if before else {}
    lines = ["# Table I: the pre-registered claims, read by rule", "",
             "Rules (`experiments/table1/claims.py`, fixed before seeds 1-2 of the ACT methods): "
             "rates are pooled over every trial of a row; intervals are Wilson 95 %.", ""]  # fmt: skip
    lines += [f"- **{k}** {v}" for k, v in RULES.items()]
    lines += [
        "",
        "| claim | task | seeds | verdict | before (one seed) | the numbers (%) |",
        "|---|---|---|---|---|---|",
    ]
    moved = []
    for c in now:
        b = then.get((c["claim"], c["task"]))
        was = b["verdict"] if b else "—"
        if b and b["verdict"] != c["verdict"]:
            moved.append(f"{c['claim']} ({c['task']}): {b['verdict']} → {c['verdict']}")
            was = f"**{was}**"
        lines.append(
            f"| {c['claim']} | {c['task']} | {_seeds_text(c)} | {c['verdict']} | {was} | {c['numbers']} |"
        )
    lines += ["", "Moved since the one-seed table: " + ("; ".join(moved) if moved else "none"), ""]
    return "\n".join(lines), {"rules": RULES, "claims": now, "before": list(then.values()), "moved": moved}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("table", nargs="?", default=str(RESULTS / "table1.json"))
    ap.add_argument("--before", default=str(RESULTS / "archive" / "table1_quick_seed0.json"))
    ap.add_argument("--out", default=None, help="folder for claims.{md,json} (default: the table's)")
    a = ap.parse_args(argv)
    from vil.core.io import atomic_write_json, atomic_write_text

    after = json.loads(Path(a.table).read_text())
    before = json.loads(Path(a.before).read_text()) if a.before and Path(a.before).exists() else None
    md, js = report(after, before)
    out = Path(a.out) if a.out else Path(a.table).parent
    atomic_write_text(out / "claims.md", md)
    atomic_write_json(out / "claims.json", js)
    print(md)
    return js


if __name__ == "__main__":
    main()
