"""The recipe study's report: every cell's rates with Wilson intervals, the pre-registered comparisons
(paired McNemar and the Bonett-Price interval of the difference) with their verdicts, and a plot.

Reads each cell's metrics files under `outputs/` (the study's own, `outputs/recipe/`, and the served
LeRobot policies' `outputs/served/`) and, for cells no longer there, `results/recipe.json`, which keeps
every trial's outcome: the report regenerates without `outputs/`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vil.core.io import atomic_write_json, atomic_write_text
from vil.core.plots import save_figure
from vil.evaluate.metrics import wilson
from vil.evaluate.stats import compare_cells

VIEWS = ("same", "symmetric", "novel")
SHIFTED = ("symmetric", "novel")
FAMILY_ORDER = ("lerobot", "e3", "e4", "e4_pooled", "e4_none", "e1", "e2_lerobot", "e2_quick", "p",
                "e6_random_frozen", "e6_imagenet_frozen", "e6_random_trained", "e6_imagenet_trained")  # fmt: skip


def _metrics(folder: Path) -> dict[str, Any]:
    """{view: trial record} of one eval folder (eval/ or eval/blind-<slot>/)."""
    out = {}
    for v in VIEWS:
        f = folder / v / "metrics.json"
        if f.is_file():
            m = json.loads(f.read_text())
            out[v] = {
                "successes": int(m["successes"]),
                "n": int(m["n"]),
                "outcomes": [bool(e["success"]) for e in m["episodes"]],
                "seeds": [int(e["seed"]) for e in m["episodes"]],
                "stage_rates": m.get("stage_rates"),
                "wall_seconds": m.get("wall_seconds"),
            }
    return out


def _train_record(run_dir: Path) -> dict[str, Any] | None:
    f = run_dir / "metrics.json"
    if not f.is_file():
        return None
    m = json.loads(f.read_text())
    keep = ("status", "global_step", "fit_seconds", "fit_seconds_all_attempts", "setup_seconds", "precision",
            "cpu_capability", "config_fingerprint", "weights", "n_trainable")  # fmt: skip
    return {k: m.get(k) for k in keep if k in m}


def live_cells(cells: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The measured record of every cell of `cells` (experiments.recipe.study.CELLS) found under outputs/."""
    out = {}
    for cid, c in cells.items():
        base = Path(c.run_dir) / "eval"
        ev = _metrics(base)
        blind = {}
        for b in sorted(base.glob("blind-*")) if base.is_dir() else []:
            blind = _metrics(b)
        if not ev and not blind:
            continue
        out[cid] = {"id": cid, "family": cid.rsplit("_s", 1)[0], "seed": c.seed, "label": c.label,
                    "overrides": list(c.overrides), "lerobot": c.lerobot, "eval": ev, "blind": blind,
                    "train": None if c.lerobot else _train_record(Path(c.run_dir))}  # fmt: skip
    return out


def merged(live: dict[str, dict], archive: Path) -> dict[str, dict]:
    """Live cells over the archived ones (a cell no longer under outputs/ keeps its archived record)."""
    old = json.loads(archive.read_text())["cells"] if archive.is_file() else {}
    return {**old, **live}


def families(cells: dict[str, dict]) -> dict[str, list[dict]]:
    fam: dict[str, list[dict]] = {}
    for c in cells.values():
        fam.setdefault(c["family"], []).append(c)
    return {k: sorted(v, key=lambda c: c["seed"]) for k, v in fam.items()}


def _as_cells(rows: Sequence[dict], field: str = "eval", seed_min: int | None = None) -> list[dict]:
    """compare_cells' input from a family's cells: their `field` trials, optionally only evaluation
    seeds >= `seed_min` (the statistics choice reads seeds 1020-1049 only)."""
    out = []
    for c in rows:
        ev = {}
        for v, t in (c.get(field) or {}).items():
            keep = [i for i, s in enumerate(t["seeds"]) if seed_min is None or s >= seed_min]
            ev[v] = {"outcomes": [t["outcomes"][i] for i in keep], "seeds": [t["seeds"][i] for i in keep]}
        out.append({"seed": c["seed"], "eval": ev})
    return out


@dataclass(frozen=True)
class Comparison:
    """A pre-registered comparison: family a minus family b on `views` (README, Hypotheses)."""

    id: str
    text: str
    a: str
    b: str
    views: tuple[str, ...]
    verdict: Callable[[float, float, tuple[float, float]], str]
    a_field: str = "eval"
    b_field: str = "eval"
    seed_min: int | None = None


def _rule(sup: Callable[[float, float], bool], ref: Callable[[float, float], bool]):
    def verdict(d: float, p: float, ci: tuple[float, float]) -> str:
        return "supported" if sup(d, p) else "refuted" if ref(d, p) else "undecided"

    return verdict


def _parity(d: float, p: float, ci: tuple[float, float]) -> str:
    if -0.15 <= ci[0] and ci[1] <= 0.15:
        return "supported"
    return "refuted" if p < 0.05 else "undecided"


def _stats_choice(d: float, p: float, ci: tuple[float, float]) -> str:
    return "pooled" if d >= 0.10 else "slot"


COMPARISONS = (
    Comparison("H0a", "LeRobot ACT, exocentric camera blinded vs plain (same view)", "lerobot", "lerobot", ("same",),
               _rule(lambda d, p: abs(d) <= 0.10 and p >= 0.05, lambda d, p: d <= -0.30 and p < 0.05), a_field="blind"),
    Comparison("H0b", "vil act (E4), exocentric camera blinded vs plain (same view)", "e4", "e4", ("same",),
               _rule(lambda d, p: d <= -0.30 and p < 0.05, lambda d, p: abs(d) <= 0.10), a_field="blind"),
    Comparison("H0c", "vil act at LeRobot's budget (E1), blinded vs plain (same view)", "e1", "e1", ("same",),
               _rule(lambda d, p: d <= -0.30 and p < 0.05, lambda d, p: abs(d) <= 0.10), a_field="blind"),
    Comparison("H1", "budget: E1 (LeRobot budget) - E4 (quick), frozen", "e1", "e4", SHIFTED,
               _rule(lambda d, p: d >= 0.20 and p < 0.05, lambda d, p: d <= 0.05)),
    Comparison("H2", "trunk trained - frozen at LeRobot's budget (E2 - E1)", "e2_lerobot", "e1", SHIFTED,
               _rule(lambda d, p: abs(d) < 0.10, lambda d, p: abs(d) >= 0.20 and p < 0.05)),
    Comparison("H2q", "trunk trained - frozen at the quick budget (E2 - E4)", "e2_quick", "e4", SHIFTED,
               _rule(lambda d, p: abs(d) < 0.10, lambda d, p: abs(d) >= 0.20 and p < 0.05)),
    Comparison("H3", "LeRobot ACT, trunk frozen - trained (E3 - LeRobot)", "e3", "lerobot", SHIFTED,
               _rule(lambda d, p: d >= -0.10, lambda d, p: d <= -0.20 and p < 0.05)),
    Comparison("H6a", "EffNet-Lite0 frozen: ImageNet - random", "e6_imagenet_frozen", "e6_random_frozen", SHIFTED,
               _rule(lambda d, p: d >= 0.15 and p < 0.05, lambda d, p: d <= 0.05)),
    Comparison("H6b-random", "EffNet-Lite0 random: trained - frozen", "e6_random_trained", "e6_random_frozen", SHIFTED,
               _rule(lambda d, p: d >= 0.15 and p < 0.05, lambda d, p: d <= 0.05)),
    Comparison("H6b-imagenet", "EffNet-Lite0 ImageNet: trained - frozen", "e6_imagenet_trained", "e6_imagenet_frozen",
               SHIFTED, _rule(lambda d, p: d >= 0.15 and p < 0.05, lambda d, p: d <= 0.05)),
    *(Comparison(f"P-{v}", f"parity on {v}: vil act train_recipe=lerobot_act - LeRobot ACT", "p", "lerobot", (v,), _parity)
      for v in VIEWS),
    Comparison("X1", "added: raw trunk features - per-slot standardisation (E4 none - E4), shifted", "e4_none", "e4",
               SHIFTED, _rule(lambda d, p: d >= 0.20 and p < 0.05, lambda d, p: d <= 0.05)),
    Comparison("stats", "feature statistics: pooled - slot (E4), seeds 1020-1049, all views", "e4_pooled", "e4",
               VIEWS, _stats_choice, seed_min=1020),
)  # fmt: skip


def compare(fam: dict[str, list[dict]], c: Comparison) -> dict[str, Any] | None:
    if c.a not in fam or c.b not in fam:
        return None
    a = _as_cells(fam[c.a], c.a_field, c.seed_min)
    b = _as_cells(fam[c.b], c.b_field, c.seed_min)
    if any(not x["eval"].get(v) for x in a + b for v in c.views):
        a = [x for x in a if all(x["eval"].get(v) for v in c.views)]
        b = [x for x in b if all(x["eval"].get(v) for v in c.views)]
    t = compare_cells(a, b, c.views, partial=True) if a and b else None
    if t is None:
        return None
    return {"id": c.id, "text": c.text, "a": c.a, "b": c.b, "views": list(c.views), **t,
            "verdict": c.verdict(t["diff"], t["p"], tuple(t["ci95"]))}  # fmt: skip


def _pooled(rows: Sequence[dict], view: str, field: str = "eval") -> tuple[int, int]:
    k = n = 0
    for c in rows:
        t = (c.get(field) or {}).get(view)
        if t:
            k, n = k + t["successes"], n + t["n"]
    return k, n


def _cell_text(k: int, n: int) -> str:
    if not n:
        return "—"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.0f} [{100 * lo:.0f}, {100 * hi:.0f}] ({k}/{n})"


def markdown(cells: dict[str, dict], comps: list[dict]) -> str:
    fam = families(cells)
    order = [f for f in FAMILY_ORDER if f in fam] + sorted(set(fam) - set(FAMILY_ORDER))
    lines = ["# Recipe study: what makes ACT view-robust here (cube)", "",
             "Success % [Wilson 95 %] (successes/trials), evaluation seeds 1000-1049 per training seed, "
             "training seeds pooled.", "",
             "| cell | training seeds | same | symmetric | novel | shifted pooled | blind: same | blind: symmetric |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for f in order:
        rows = fam[f]
        sh = [_pooled(rows, v) for v in SHIFTED]
        cols = [_cell_text(*_pooled(rows, v)) for v in VIEWS]
        cols.append(_cell_text(sum(k for k, _ in sh), sum(n for _, n in sh)))
        cols += [_cell_text(*_pooled(rows, v, "blind")) for v in ("same", "symmetric")]
        seeds = ", ".join(str(c["seed"]) for c in rows)
        lines.append(f"| {f}: {rows[0]['label']} | {seeds} | " + " | ".join(cols) + " |")
    lines += ["", "## Pre-registered comparisons (a - b, paired on evaluation and training seeds)", "",
              "| id | comparison | views | seeds | Δ points [95 %] | discordant a/b | McNemar p | verdict |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in comps:
        lo, hi = c["ci95"]
        lines.append(f"| {c['id']} | {c['text']} | {'+'.join(c['views'])} | {', '.join(map(str, c['seeds']))} | "
                     f"{100 * c['diff']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] | {c['a_only']}/{c['b_only']} | "
                     f"{c['p']:.2g} | {c['verdict']} |")  # fmt: skip
    missing = [c.id for c in COMPARISONS if c.id not in {x["id"] for x in comps}]
    if missing:
        lines += ["", f"Not yet measured (a cell missing): {', '.join(missing)}."]
    lines += [
        "",
        "Regenerate: `python -m experiments.recipe.study report` (cells: `python -m experiments.recipe.study list`).",
    ]
    return "\n".join(lines) + "\n"


def _plot(cells: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fam = families(cells)
    order = [f for f in FAMILY_ORDER if f in fam] + sorted(set(fam) - set(FAMILY_ORDER))
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(order) + 2), 3.4))
    x = np.arange(len(order))
    for i, v in enumerate(VIEWS):
        ks = [_pooled(fam[f], v) for f in order]
        r = np.array([k / n if n else np.nan for k, n in ks])
        err = np.array([[rr - wilson(k, n)[0], wilson(k, n)[1] - rr] if n else [0, 0]
                        for rr, (k, n) in zip(r, ks, strict=True)]).T  # fmt: skip
        ax.bar(x + (i - 1) * 0.27, 100 * r, 0.27, yerr=100 * np.clip(err, 0, None), capsize=2, label=v)
    ax.set_xticks(x, order, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success % (Wilson 95 %)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8, ncol=3)
    ax.set_title("transfer_cube, 50 trials per view and training seed")
    fig.tight_layout()
    save_figure(fig, path)


def write_report(outputs: Path, results: Path) -> dict[str, Any]:
    """results/recipe.{md,json,csv,png} from the live cells under `outputs` and the archive."""
    from experiments.recipe.study import CELLS

    results.mkdir(parents=True, exist_ok=True)
    cells = merged(live_cells(CELLS), results / "recipe.json")
    fam = families(cells)
    comps = [r for c in COMPARISONS if (r := compare(fam, c)) is not None]
    md = markdown(cells, comps)
    atomic_write_text(results / "recipe.md", md)
    csv = ["cell,family,seed,probe,view,successes,trials"]
    for cid, c in sorted(cells.items()):
        for field in ("eval", "blind"):
            for v, t in (c.get(field) or {}).items():
                csv.append(f"{cid},{c['family']},{c['seed']},{'plain' if field == 'eval' else 'blind'},{v},"
                           f"{t['successes']},{t['n']}")  # fmt: skip
    atomic_write_text(results / "recipe.csv", "\n".join(csv) + "\n")
    record = {"cells": cells, "comparisons": comps}
    atomic_write_json(results / "recipe.json", record)
    if cells:
        _plot(cells, results / "recipe.png")
    print(md)
    return record
