"""A table's caption: the reduction rule (mean ± std over seeds, pooled Wilson interval, the paper's
numbers) and what the cells recorded of their recipe, seeds, cells and compute."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from vil.cells.cell import train_seconds
from vil.table.sources import method_of, predates_feature_stats_fix


def _predates_text(done: Sequence[dict[str, Any]]) -> str:
    old = sorted({method_of(c) for c in done if predates_feature_stats_fix(c)})
    if not old:
        return ""
    n = sum(predates_feature_stats_fix(c) for c in done)
    return (
        f" {n} cells ({', '.join(old)}) predate the per-camera feature-statistics fix: their shared trunk "
        "standardised the exocentric camera with the wrist camera's statistics (experiments/recipe/)."
    )


def _fewer_seeds_text(rows: Sequence[dict[str, Any]], seeds: list[int]) -> str:
    """' (seeds [0] only: act on insertion, vil)': the methods whose measured rows pool fewer seeds
    than the table, named on their task where another task of theirs has every seed."""
    short: dict[tuple, dict[str, set]] = {}
    tasks: dict[str, set] = {}
    for r in rows:
        if r.get("status") == "ok" and r.get("seeds"):
            tasks.setdefault(r["method"], set()).add(r["task"])
            if r["seeds"] != seeds:
                short.setdefault(tuple(r["seeds"]), {}).setdefault(r["method"], set()).add(r["task"])
    parts = []
    for k, ms in sorted(short.items()):
        names = [m if ts == tasks[m] else f"{m} on {', '.join(sorted(ts))}" for m, ts in ms.items()]
        parts.append(f" (seeds {list(k)} only: {', '.join(names)})")
    return "".join(parts)


def caption(cells: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]]) -> str:
    done = [c for c in cells if c["status"] == "done"]
    presets = sorted({c.get("preset", "?") for c in cells if "preset" in c or not c.get("untimed")}) or ["?"]
    sizes = sorted({"x".join(map(str, c["image_hw"])) for c in done if c.get("image_hw")})
    steps_text = _budget_text(done)
    recipes = sorted({c["train_recipe"] for c in done if c.get("train_recipe", "none") != "none"})
    batches = sorted({c["batch_size"] for c in done if c.get("batch_size")})
    if recipes:  # a training-recipe overlay (conf/train_recipe/): named with the batch it trains at
        steps_text += f", training recipe {', '.join(recipes)} (batch {', '.join(map(str, batches))})"
    weights = sorted(
        {c.get("weights") or "?" for c in done if "weights" in c or not c.get("untimed")}
        | {w for c in done for w in c.get("weights_in_table", [])}
    )
    precisions = sorted({c["precision"] for c in done if c.get("precision")})
    unrecorded = sum(not c.get("precision") for c in done)
    precision_text = ", ".join(precisions) or "not recorded"
    if precisions and unrecorded:
        precision_text += f" ({unrecorded} older cells did not record theirs)"
    trials = sorted({c["protocol"]["n_trials"] for c in done if c["protocol"].get("n_trials")})
    seeds = sorted({c["seed"] for c in done})
    fewer = _fewer_seeds_text(rows, seeds)
    wall = sum(c.get("wall_seconds", 0) for c in cells)
    fit = sum(train_seconds(c.get("train") or {}) for c in done)
    setup = sum((c.get("train") or {}).get("setup_seconds") or 0 for c in done)
    ev = sum(e.get("wall_seconds") or 0 for c in done for e in c.get("eval", {}).values())
    n_fail = sum(c["status"] == "failed" for c in cells)
    n_missing = sum(r["status"] == "missing" for r in rows)
    untimed = sum(bool(c.get("untimed")) for c in done)
    untimed_text = (
        f"; {untimed} done cells restored from an older table file, which kept no timings, are not counted "
        "in these compute figures"
        if untimed
        else ""
    )
    smoke = (
        "SMOKE PRESET: these numbers test the plumbing only (a few training steps, a few short trials); "
        "they say nothing about any method. "
        if "smoke" in presets
        else ""
    )
    return smoke + (
        f"Success rate (%) per task and viewpoint: mean ± std over training seeds {seeds}{fewer} of each seed's "
        f"success over its trials, [Wilson 95 % interval of all trials pooled]; 'paper' = Table I of the "
        f"VIL paper (3 seeds x 20 trials, ImageNet-pretrained backbones). Ours: preset {', '.join(presets)}, "
        f"images {', '.join(sizes) or '?'}, {steps_text}, "
        f"{', '.join(map(str, trials)) or '?'} trials per view and seed (evaluation seeds from 1000), "
        f"backbone weights: {'; '.join(weights)}; precision: {precision_text}. Cells: {len(done)} done, {n_fail} failed, "
        f"{n_missing} view cells missing. Compute recorded by the done cells: {fit / 3600:.2f} h training, "
        f"{setup / 3600:.2f} h data set-up and feature caches, {ev / 3600:.2f} h evaluation (2 CPU cores "
        f"where run here); sweep wall time {wall / 3600:.2f} h (cells trained before the sweep count only "
        f"their skip{untimed_text}).{_predates_text(done)}"
    )


def _budget_text(done: Sequence[dict[str, Any]]) -> str:
    """The training budget: the most common one, and a method's own where it differs
    ("2000 training steps (dp: 10000 steps at lr 0.001)")."""
    budgets: dict[tuple, set[str]] = {}
    for c in done:
        if c.get("max_steps"):
            budgets.setdefault((c["max_steps"], c.get("lr")), set()).add(method_of(c))
    if not budgets:
        return "? training steps"
    counts = Counter(c.get("max_steps") for c in done if c.get("max_steps"))
    base = max(counts, key=lambda k: (counts[k], -k))
    own = [
        f"{', '.join(sorted(ms))}: {n} steps" + (f" at lr {lr:g}" if lr is not None else "")
        for (n, lr), ms in sorted(budgets.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0))
        if n != base
    ]
    return f"{base} training steps" + (f" ({'; '.join(own)})" if own else "")


def aside_text(aside: Sequence[dict[str, Any]]) -> str:
    """The caption's sentence on the cells set aside (another recipe than their row's: a changed budget,
    lr, image size, ...): shown apart, never averaged in."""
    if not aside:
        return ""
    return (
        " Not mixed in (trained with another recipe than their row's): "
        + "; ".join(
            f"{method_of(c)} {c['task']} seed {c['seed']} ({c.get('max_steps', '?')} steps)" for c in aside
        )
        + "."
    )
