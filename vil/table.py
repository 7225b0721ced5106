"""`python -m vil.table <sweep dir | table.json>... [--out DIR] [--layout table1|robustness]`: a sweep's table.

A pure function of one or more sweep folders, or of table JSON files written earlier.

Reads every cell's `result.json` (see vil.sweep), reduces over training seeds and writes
table1.md / table1.csv / table1.tex / table1.png (and table1.json with every number) into the sweep
folder or `--out`. Per (task, method, view): mean ± std over seeds of the per-seed success rate over
its trials, the Wilson 95 % interval of all trials pooled, and the paper's number (the VIL paper, Table I).
Missing cells print as `missing`, failed ones as `failed`; ego-only cells under symmetric / novel
print `n/a` as in the paper. Table I's Markdown adds the insertion reward stages, the 700-step
horizon, the paired comparisons and each cell's own record of its compute. Also the Hydra
callback that runs it at the end of a multirun.

Layouts: `table1` (the paper's seven methods x both tasks, files table1.*) and `robustness`
(conf/sweep/robustness.yaml: the random-init baselines and each robustness mechanism overlay as its
own method, e.g. `act+plucker`, on the tasks present, files robustness.*). A method is the
experiment plus its mechanism tag; results written before mechanisms existed are plain experiments.

A table's JSON keeps every cell's record (without tracebacks), so it is itself an archive: pass it
where a sweep folder goes to merge cells whose folders are gone (a purged cluster scratch, another
machine). JSON files written before they kept records are read back from their rows, exactly where
a row holds a single seed; their cells carry no timings, and the caption says how many.
"""

from __future__ import annotations

import argparse
import csv
import functools
import io
import json
import math
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback

from vil.config import sweep_columns
from vil.errors import cli
from vil.evaluate.metrics import wilson
from vil.io import atomic_write_text
from vil.runs import SUPERSEDED
from vil.sweep import RESULT, train_seconds

__all__ = ["build_table", "TableCallback", "PAPER"]  # and METHODS, read from the sweep config (__getattr__)

# Table I's columns are the experiments `conf/sweep/table1.yaml` sweeps, labelled by its `sweep.labels`
# (`METHODS`, read from that config when first used): a new experiment overlay joins the table when
# the sweep sweeps it, not by existing.
TASKS = ("transfer_cube", "insertion")
VIEWS = ("same", "symmetric", "novel")
# The paper's Table I (success %, 3 seeds x 20 trials), by method. Missing: n/a in the paper (ego-only
# has no exocentric camera to move).
_PAPER_COLUMNS = ("act", "dp", "act_res18_res50", "act_res_vit", "act_all_swin", "vil", "act_ego_only")
PAPER: dict[tuple[str, str], dict[str, float]] = {
    key: {m: v for m, v in zip(_PAPER_COLUMNS, row, strict=True) if v is not None}
    for key, row in {
        ("transfer_cube", "same"): [93.3, 76.7, 91.7, 90.0, 88.3, 91.7, 83.3],
        ("transfer_cube", "symmetric"): [21.7, 11.7, 33.3, 71.7, 70.0, 83.3, None],
        ("transfer_cube", "novel"): [3.3, 18.3, 23.3, 1.7, 76.7, 93.3, None],
        ("insertion", "same"): [50.0, 43.3, 36.7, 33.3, 43.3, 56.7, 46.7],
        ("insertion", "symmetric"): [13.3, 8.3, 28.3, 6.7, 35.0, 51.7, None],
        ("insertion", "novel"): [1.7, 13.3, 20.0, 5.0, 33.3, 53.3, None],
    }.items()
}


def __getattr__(name: str) -> Any:
    """`METHODS` (experiment -> label, Table I's columns) and `COMPARISONS`, from the sweep's config."""
    if name == "METHODS":
        return sweep_columns("table1")
    if name == "COMPARISONS":  # the pre-registered ones (experiments/table1/README.md)
        methods = sweep_columns("table1")
        return [(m, "act") for m in methods if m != "act"] + [("vil", "act_all_swin")]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# Robustness layout (experiments/robustness/): baselines first, then each mechanism on `act`, in
# the order of the pre-registration; arm removal, view_stable_objects and hires (added post hoc) last.
MECHANISMS = ("augment", "plucker", "view_stable", "pretrain", "pretrain_wide", "pretrain_appearance",
              "pretrain_wide_appearance", "multiview", "arm_removal", "view_stable_objects", "hires")  # fmt: skip
ROBUSTNESS: dict[str, str] = {
    "act": "ACT (random init)",
    "vil": "VIL res&swin (random init)",
    **{f"act+{m}": f"ACT + {m}" for m in MECHANISMS},
}
# The pretrained-trunk study (experiments/pretrained/): the core pair beside the random-init baselines
PRETRAINED: dict[str, str] = {
    "act": "ACT (ResNet18, random init)",
    "vil": "VIL res&swin (random init)",
    "vil_effnet_random": "VIL res&effnet-lite0 (exo random init, frozen)",
    "vil_effnet_imagenet": "VIL res&effnet-lite0 (exo ImageNet, frozen)",
}
LAYOUTS: dict[str, dict[str, Any]] = {
    "table1": {"methods": None, "tasks": TASKS, "stem": "table1", "title": "Table I (reproduction)"},
    "pretrained": {
        "methods": PRETRAINED,
        "tasks": None,
        "stem": "pretrained",
        "title": "Frozen ImageNet features on the exocentric camera (experiments/pretrained/)",
    },
    "robustness": {
        "methods": ROBUSTNESS,
        "tasks": None,  # the tasks the folders hold (the cube; insertion for the best mechanism)
        "stem": "robustness",
        "title": "Viewpoint robustness without ImageNet weights (experiments/robustness/)",
    },
}


def method_of(cell: dict[str, Any]) -> str:
    """The table row of a cell: its experiment plus its mechanism tag (`act+plucker`)."""
    return str(cell.get("method") or cell["experiment"])


@functools.cache
def _shares_a_trunk(method: str) -> bool:
    """Does the method's encoder run one trunk for every camera (`act`: one ResNet18)?"""
    from vil.config import compose

    exp, _, mech = method.partition("+")
    try:
        cfg = compose("train", [f"experiment={exp}", *([f"mechanism={mech}"] if mech else [])])
    except Exception:  # noqa: BLE001 - a method no longer in conf/ (an archived row): not known to share
        return False
    return bool(cfg.encoder.get("shared"))


def predates_feature_stats_fix(cell: Mapping[str, Any]) -> bool:
    """Was the cell trained with version-1 feature statistics (a shared trunk standardising every camera
    with its first camera's statistics)? Cells recorded before the version was kept: by their method."""
    from vil.runs import FEATURE_STATS_VERSION

    v = cell.get("feature_stats_version")
    if v is not None:
        return int(v) < FEATURE_STATS_VERSION
    return _shares_a_trunk(method_of(cell))


def _predates_text(done: Sequence[dict[str, Any]]) -> str:
    old = sorted({method_of(c) for c in done if predates_feature_stats_fix(c)})
    if not old:
        return ""
    n = sum(predates_feature_stats_fix(c) for c in done)
    return (
        f" {n} cells ({', '.join(old)}) predate the per-camera feature-statistics fix: their shared trunk "
        "standardised the exocentric camera with the wrist camera's statistics (experiments/recipe/)."
    )


def paper_value(task: str, method: str, view: str) -> float | None:
    return PAPER.get((task, view), {}).get(method)


def _cells_of_table_json(path: Path) -> list[dict[str, Any]]:
    """The cells a table JSON holds: its records, or (older files) what its rows say of each cell."""
    try:
        t = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not a table JSON written by vil.table: {e}") from None
    if not isinstance(t, dict) or not {"rows", "cells"} <= set(t):
        raise ValueError(f"{path} is not a table JSON written by vil.table (needs 'rows' and 'cells')")
    # what an older file's caption says of all its cells (one preset, size and step count; weights)
    said = re.search(
        r"preset (?P<preset>[^,]+), images (?P<h>\d+)x(?P<w>\d+), (?P<steps>\d+) training steps, .*?"
        r"backbone weights: (?P<weights>.*?)(?:; precision: [^.]*)?\. Cells:",
        t.get("caption", ""),
    )
    cells = []
    for c in t["cells"]:
        c = dict(c)
        if c["status"] == "done" and "eval" not in c:  # written before tables kept the records
            m = method_of(c)
            mine = [
                r for r in t["rows"] if r["task"] == c["task"] and r["method"] == m and r["status"] == "ok"
            ]
            if any(r["seeds"] != [c["seed"]] for r in mine):
                raise ValueError(
                    f"{path}: the row of {m} / {c['task']} pools seeds {mine[0]['seeds']}; a table JSON "
                    "written before tables kept cell records restores only single-seed rows"
                )
            c["eval"] = {
                r["view"]: {
                    "n": r["trials"],
                    "successes": r["successes"],
                    "success_rate": r["successes"] / r["trials"],
                    "wilson95": [w / 100 for w in r["wilson95"]],
                    "stage_rates": {k: v / 100 for k, v in r["stage_rates"].items()},
                }
                for r in mine
            }
            c["protocol"] = {"conditions": list(c["eval"]), "n_trials": mine[0]["trials"] if mine else None}
            c["untimed"] = True
            if said:
                c.update(
                    preset=said["preset"],
                    image_hw=[int(said["h"]), int(said["w"])],
                    max_steps=int(said["steps"]),
                    weights_in_table=said["weights"].split("; "),
                )
        if not c["cell_dir"].startswith(f"{path.name}/"):  # an archive rewritten from its own report
            c["cell_dir"] = f"{path.name}/{c['cell_dir']}"
        cells.append(c)
    return cells


def archived_hours(table_json: Path) -> dict[str, float] | None:
    """The compute an older table JSON's caption recorded for its cells (it kept no per-cell timings);
    parsed beside `caption`, which writes that sentence."""
    cap = json.loads(table_json.read_text()).get("caption", "")
    m = re.search(
        r"Compute recorded by the done cells: ([\d.]+) h training, ([\d.]+) h data set-up and feature "
        r"caches, ([\d.]+) h evaluation",
        cap,
    )
    return dict(zip(("train", "setup", "eval"), map(float, m.groups()), strict=True)) if m else None


RECIPE_FIELDS = ("preset", "image_hw", "max_steps", "precision")


def same_recipe(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Were two cells trained the same way but for the seed? By their `recipe` hashes when both have
    one (vil.train.resolve_run), else by what both recorded of preset, image size, steps, precision."""
    if a.get("recipe") and b.get("recipe"):
        return a["recipe"] == b["recipe"]
    return all(a[k] == b[k] for k in RECIPE_FIELDS if a.get(k) is not None and b.get(k) is not None)


def _reference(group: list[dict[str, Any]]) -> dict[str, Any]:
    """The recipe a (method, task) row is built from: the one most done cells with a recipe hash share,
    ties to the most recently finished; rows of older cells only: the first source's."""
    hashed = [c for c in group if c["status"] == "done" and c.get("recipe")]
    if not hashed:
        return next((c for c in group if c["status"] == "done"), group[0])
    count: dict[str, int] = {}
    for c in hashed:
        count[c["recipe"]] = count.get(c["recipe"], 0) + 1
    return max(hashed, key=lambda c: (count[c["recipe"]], c.get("finished_at") or ""))


def merge_sources(per_source: Sequence[list[dict[str, Any]]]) -> tuple[list[dict], list[dict]]:
    """(kept, set aside) cells of several sources. Within a (method, task) row every kept cell shares
    one training recipe (see `_reference`); a (method, task, seed) found in several sources is taken
    from the first that finished it with that recipe. Cells of another recipe are returned apart:
    a changed budget is never averaged with the old one."""
    flat = [c for cells in per_source for c in cells]
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for c in flat:
        groups.setdefault((method_of(c), c["task"]), []).append(c)
    kept: dict[tuple, dict[str, Any]] = {}
    aside: list[dict[str, Any]] = []
    for (m, task), group in groups.items():
        ref = _reference(group)
        for c in group:
            key = (m, task, c["seed"])
            if c["status"] == "done" and not same_recipe(c, ref):
                if not any((method_of(a), a["task"], a["seed"]) == key and same_recipe(a, c) for a in aside):
                    aside.append(c)  # once, though several sources hold it
            elif key not in kept or (kept[key]["status"] != "done" and c["status"] == "done"):
                kept[key] = c
    return list(kept.values()), aside


def load_cells(sweep_dir: Path | Sequence[Path]) -> list[dict[str, Any]]:
    """Every cell's result of one folder (or table JSON), or of several, merged by `merge_sources`
    (baselines can come from another sweep or an archived table). Cells of another training recipe
    than their row's are left out; `load_cells_and_aside` returns them too."""
    return load_cells_and_aside(sweep_dir)[0]


def load_cells_and_aside(sweep_dir: Path | Sequence[Path]) -> tuple[list[dict], list[dict]]:
    dirs = list(sweep_dir) if isinstance(sweep_dir, (list, tuple)) else [sweep_dir]
    per_source = []
    for d in map(Path, dirs):
        cells = _load_one(d)
        if len(dirs) > 1 and not d.is_file():
            cells = [{**c, "cell_dir": f"{d.name}/{c['cell_dir']}"} for c in cells]
        per_source.append(cells)
    return merge_sources(per_source)


def _load_one(sweep_dir: Path) -> list[dict[str, Any]]:
    if Path(sweep_dir).is_file():
        return _cells_of_table_json(Path(sweep_dir))
    cells = []
    for f in sorted(Path(sweep_dir).rglob(RESULT)):
        if SUPERSEDED in f.relative_to(sweep_dir).parts:
            continue  # cells of an older training config, kept aside (vil.train.supersede)
        try:
            r = json.loads(f.read_text())
        except json.JSONDecodeError:
            continue  # a cell being written by a running job
        r["cell_dir"] = str(f.parent.relative_to(sweep_dir))
        if (f.parent / "logs").is_dir():  # how many times training started (killed ones included)
            r["log_attempts"] = sum(1 for _ in (f.parent / "logs").glob("attempt*"))
        for view, e in (r.get("eval") or {}).items():  # results written before they kept the outcomes
            m = f.parent / "eval" / view / "metrics.json"
            if e.get("outcomes") is None and m.exists():
                res = json.loads(m.read_text())
                if res.get("episodes") and len(res["episodes"]) == e.get("n"):
                    eps = sorted(res["episodes"], key=lambda x: x["seed"])
                    e["outcomes"] = [int(bool(x["success"])) for x in eps]
                    e["seeds"] = (res.get("protocol") or {}).get("seeds")
        run_metrics = f.parent / "metrics.json"  # the cell's own run: fills figures older results lack
        if r.get("train") is not None and "setup_seconds" not in r["train"] and run_metrics.exists():
            r["train"]["setup_seconds"] = json.loads(run_metrics.read_text()).get("setup_seconds")
        cells.append(r)
    return cells


def reduce(
    cells: Sequence[dict[str, Any]],
    methods: Sequence[str] | None = None,
    tasks: Sequence[str] | None = None,
    views: Sequence[str] = VIEWS,
) -> list[dict[str, Any]]:
    """One row per (task, method, view) of the expected grid, plus any other method found."""
    methods = list(methods or sweep_columns("table1"))
    methods += sorted({method_of(c) for c in cells} - set(methods))
    tasks = list(tasks or TASKS)
    rows = []
    for task in tasks:
        for m in methods:
            mine = [c for c in cells if c["task"] == task and method_of(c) == m]
            done = [c for c in mine if c["status"] == "done"]
            for v in views:
                row: dict[str, Any] = {
                    "task": task,
                    "method": m,
                    "label": sweep_columns("table1").get(m) or ROBUSTNESS.get(m) or PRETRAINED.get(m, m),
                    "view": v,
                    "paper": paper_value(task, m, v),
                    "seeds": sorted(c["seed"] for c in done if v in c["eval"]),
                }
                per_seed = [c["eval"][v] for c in done if v in c["eval"]]
                if per_seed:
                    rates = [100 * e["success_rate"] for e in per_seed]
                    k, n = sum(e["successes"] for e in per_seed), sum(e["n"] for e in per_seed)
                    mean = sum(rates) / len(rates)
                    std = (
                        math.sqrt(sum((r - mean) ** 2 for r in rates) / (len(rates) - 1))
                        if len(rates) > 1
                        else None
                    )
                    lo, hi = wilson(k, n)
                    row.update(
                        status="ok",
                        mean=mean,
                        std=std,
                        successes=k,
                        trials=n,
                        wilson95=[100 * lo, 100 * hi],
                        per_seed=rates,
                        stage_rates={
                            s: 100 * sum(e["stage_rates"][s] * e["n"] for e in per_seed) / n
                            for s in per_seed[0]["stage_rates"]
                        },
                    )
                elif (
                    done
                    and v != "same"
                    and all(c.get("protocol", {}).get("conditions") == ["same"] for c in done)
                ):
                    row["status"] = "n/a"  # no exocentric camera
                elif any(c["status"] == "failed" for c in mine):
                    row["status"] = "failed"
                    row["error"] = next(c.get("error") for c in mine if c["status"] == "failed")
                elif any(c["status"] == "running" for c in mine):
                    row["status"] = "running"
                else:
                    row["status"] = "missing"
                rows.append(row)
    return rows


def comparisons(
    cells: Sequence[dict[str, Any]], pairs: Sequence[tuple[str, str]] | None = None, views=VIEWS
) -> list[dict[str, Any]]:
    """Exact McNemar of method a against b per task and view over every paired trial (same training
    seed and evaluation seed), with the smallest difference the design detects at 80 % power. A
    training seed whose cells cannot pair (an archived cell kept only counts) is left out and named
    (`unpaired_seeds`), never estimated.
    `pairs` default: the pre-registered comparisons of Table I (experiments/table1/README.md): each
    method against `act`, and `vil` against `act_all_swin`."""
    from vil.evaluate.stats import compare_cells

    if pairs is None:
        pairs = __getattr__("COMPARISONS")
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


def comparisons_markdown(comps: Sequence[dict[str, Any]]) -> str:
    if not comps:
        return ""
    lines = ["## Paired comparisons (exact McNemar on the shared evaluation seeds, α = 0.05)", "",
             "| task | a vs b | view | training seeds | pairs | a − b (points) | a only / b only | p | "
             "detectable at 80 % power |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in comps:
        if c["status"] != "ok":
            if c["status"] == "unpaired":
                lines.append(f"| {c['task']} | {c['a']} vs {c['b']} | {c['view']} | | | | | unpaired: "
                             "some cell kept no per-trial outcomes | |")  # fmt: skip
            continue
        det = "none at this n" if c["detectable_80"] is None else f"{100 * c['detectable_80']:.1f} points"
        star = " *" if c["p"] < 0.05 else ""
        left = c.get("unpaired_seeds") or {}
        seeds = str(c["seeds"]) + "".join(f" (not {s}: {why})" for s, why in left.items())
        lines.append(
            f"| {c['task']} | {c['a']} vs {c['b']} | {c['view']} | {seeds} | {c['n']} | "
            f"{100 * c['diff']:+.1f} | {c['a_only']} / {c['b_only']} | {c['p']:.3g}{star} | {det} |"
        )
    lines.append("")
    lines.append("`*`: p < 0.05. 'detectable': the smallest difference McNemar finds with 80 % power at this "
                 "number of pairs and this share of discordant pairs (Connor 1987).")  # fmt: skip
    return "\n".join(lines) + "\n\n"


def _cell_text(r: dict[str, Any], interval: bool = True) -> str:
    if r["status"] != "ok":
        return r["status"]
    s = f"{r['mean']:.1f}"
    s += f" ± {r['std']:.1f}" if r["std"] is not None else ""
    if interval:
        s += f" [{r['wilson95'][0]:.0f}, {r['wilson95'][1]:.0f}]"
    return s


def _paper_text(r: dict[str, Any]) -> str:
    return "n/a" if r["paper"] is None else f"{r['paper']:.1f}"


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


def compute_markdown(cells: Sequence[dict[str, Any]], methods: Sequence[str]) -> str:
    """The per-cell compute section: what each done cell recorded of itself, in minutes, by task and
    method (the table's order) and seed, and the sum; cells restored without timings are named."""
    done = [c for c in cells if c["status"] == "done"]
    timed = [c for c in done if not c.get("untimed")]
    if not timed:
        return ""
    order = {m: i for i, m in enumerate(methods)}
    timed.sort(key=lambda c: (TASKS.index(c["task"]) if c["task"] in TASKS else 9,
                              order.get(method_of(c), len(order)), c["seed"]))  # fmt: skip
    out = io.StringIO()
    out.write(
        "## Compute per cell (minutes, from each cell's own record)\n\n"
        "| task | method | seed | training | set-up & feature caches | evaluation | total | samples/s |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    total = {"train_s": 0.0, "setup_s": 0.0, "eval_s": 0.0, "total_s": 0.0}
    partial = False
    for c in timed:
        r = cell_cost(c)
        for k in total:
            total[k] += r[k]
        partial = partial or r["train_last_attempt_only"]
        sps = f"{r['samples_per_s']:.1f}" if r["samples_per_s"] else "?"
        mins = [f"{r[k] / 60:.1f}" for k in ("train_s", "setup_s", "eval_s", "total_s")]
        if r["train_last_attempt_only"]:
            mins[0] += " †"
        out.write(f"| {c['task']} | `{method_of(c)}` | {c['seed']} | {' | '.join(mins)} | {sps} |\n")
    out.write(
        f"| all | {len(timed)} cells | | "
        + " | ".join(f"{total[k] / 3600:.2f} h" for k in ("train_s", "setup_s", "eval_s", "total_s"))
        + " | |\n\n"
    )
    if partial:
        out.write(
            "†: trained in more than one attempt (its log folder holds several) before the training "
            "clock spanned attempts: the figure is the last attempt's time only, short of what the cell "
            "took.\n\n"
        )
    untimed = [c for c in done if c.get("untimed")]
    if untimed:
        out.write(
            "Not recorded (restored from an older table file that kept no timings): "
            + ", ".join(f"`{method_of(c)}` {c['task']} seed {c['seed']}" for c in untimed)
            + ".\n\n"
        )
    return out.getvalue()


def cost_summary(sweep: Path | list[Path]) -> dict:
    """What a sweep's cells recorded of their own compute (training, data set-up / feature caches,
    evaluation), per cell and summed: the sweep's wall time on a serial launcher. Untimed cells
    (restored from a table JSON without timings) are listed and left out of the sums; missing Table I
    cells are listed, not estimated (`make bench`: experiments/bench/sweep.json)."""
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
    expected = {(m, t, s) for m in sweep_columns("table1") for t in TASKS for s in seeds}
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


def horizon_rows(cells: Sequence[dict[str, Any]], methods: Sequence[str]) -> dict[str, list[dict[str, Any]]]:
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
        out[h] = reduce(at, methods=found, tasks=tasks)  # `at` holds no method outside `found`
    return out


def horizons_markdown(by_steps: Mapping[str, Sequence[dict[str, Any]]]) -> str:
    out = io.StringIO()
    for h, rows in by_steps.items():
        for task in dict.fromkeys(r["task"] for r in rows):
            out.write(f"## {task} evaluated for {h} steps (the same policies and evaluation seeds)\n\n")
            # cells trained before the longer evaluation existed have none: each row names its seeds
            out.write(
                "| method | "
                + " | ".join(VIEWS)
                + " | training seeds |\n|---|"
                + "---|" * (len(VIEWS) + 1)
                + "\n"
            )
            for m in dict.fromkeys(r["method"] for r in rows if r["task"] == task):
                rs = {r["view"]: r for r in rows if r["task"] == task and r["method"] == m}
                label = next(iter(rs.values()))["label"]
                seeds = sorted({s for r in rs.values() for s in r.get("seeds") or []})
                out.write(
                    f"| {label} (`{m}`) | "
                    + " | ".join(_cell_text(rs[v]) for v in VIEWS if v in rs)
                    + f" | {', '.join(map(str, seeds))} |\n"
                )
            out.write("\n")
    return out.getvalue()


def to_markdown(
    rows, cap: str, title: str = "Table I (reproduction)", comps=None, horizons=None, compute: str = ""
) -> str:
    out = io.StringIO()
    out.write(f"# {title}\n\n")
    if cap.startswith("SMOKE PRESET"):  # said before the numbers, not only in the caption below them
        out.write(f"> **{cap.split('. ')[0]}.**\n\n")
    for task in dict.fromkeys(r["task"] for r in rows):
        out.write(
            f"## {task}\n\n| method | " + " | ".join(f"{v} (ours) | {v} (paper)" for v in VIEWS) + " |\n"
        )
        out.write("|---|" + "---|---|" * len(VIEWS) + "\n")
        for m in dict.fromkeys(r["method"] for r in rows if r["task"] == task):
            rs = {r["view"]: r for r in rows if r["task"] == task and r["method"] == m}
            label = next(iter(rs.values()))["label"]
            cells = " | ".join(f"{_cell_text(rs[v])} | {_paper_text(rs[v])}" for v in VIEWS if v in rs)
            out.write(f"| {label} (`{m}`) | {cells} |\n")
        out.write("\n")
    stage = [r for r in rows if r["status"] == "ok" and r["task"] == "insertion"]
    if stage:
        out.write("## Insertion reward stages (% of trials reaching each stage, pooled over seeds)\n\n")
        out.write(
            "| method | view | 1 touch both | 2 both lifted | 3 peg in socket | 4 peg touches pin (success) |\n|---|---|---|---|---|---|\n"
        )
        for r in stage:
            st = r["stage_rates"]
            out.write(
                f"| {r['label']} | {r['view']} | " + " | ".join(f"{st[s]:.0f}" for s in sorted(st)) + " |\n"
            )
        out.write("\n")
    out.write(horizons_markdown(horizons or {}))
    out.write(comparisons_markdown(comps or []))
    out.write(compute)
    out.write(f"*{cap}*\n")
    return out.getvalue()


def to_csv(rows) -> str:
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(
        [
            "task",
            "method",
            "view",
            "status",
            "mean",
            "std",
            "wilson_lo",
            "wilson_hi",
            "successes",
            "trials",
            "seeds",
            "paper",
        ]
    )
    for r in rows:
        ok = r["status"] == "ok"
        w.writerow([
            r["task"], r["method"], r["view"], r["status"],
            f"{r['mean']:.2f}" if ok else "", f"{r['std']:.2f}" if ok and r["std"] is not None else "",
            f"{r['wilson95'][0]:.2f}" if ok else "", f"{r['wilson95'][1]:.2f}" if ok else "",
            r.get("successes", ""), r.get("trials", ""), " ".join(map(str, r["seeds"])),
            "" if r["paper"] is None else r["paper"],
        ])  # fmt: skip
    return out.getvalue()


def to_latex(rows, cap: str) -> str:
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    lines = [
        "\\begin{table}[t]\\centering\\small",
        "\\begin{tabular}{ll" + "c" * len(methods) + "}",
        "\\toprule",
        "task & view & "
        + " & ".join(
            (sweep_columns("table1").get(m) or ROBUSTNESS.get(m, m)).replace("&", "\\&") for m in methods
        )
        + " \\\\",
        "\\midrule",
    ]
    for task in tasks:
        for v in VIEWS:
            cells = []
            for m in methods:
                r = next((r for r in rows if r["task"] == task and r["method"] == m and r["view"] == v), None)
                if r is None:
                    cells.append("")
                    continue
                ours = _cell_text(r, interval=False).replace("±", "$\\pm$")
                cells.append(f"{ours} ({_paper_text(r)})")
            lines.append(f"{task.replace('_', ' ')} & {v} & " + " & ".join(cells) + " \\\\")
        lines.append("\\midrule")
    lines[-1] = "\\bottomrule"
    tex_cap = cap.replace("%", "\\%").replace("&", "\\&")
    lines += ["\\end{tabular}", "\\caption{Ours (paper). " + tex_cap + "}", "\\end{table}"]
    return "\n".join(lines) + "\n"


def build_table(
    sweep_dir: str | Path | Sequence[str | Path], out: str | Path | None = None, layout: str = "table1"
) -> dict[str, Any]:
    """Write <stem>.md / .csv / .tex / .json / .png of the layout into `out` (default: the first
    sweep folder). Several folders are merged (see load_cells)."""
    from vil.plots import plot_table

    if layout not in LAYOUTS:
        raise ValueError(f"layout {layout!r} is not one of {sorted(LAYOUTS)}")
    lay = dict(LAYOUTS[layout])
    if lay["methods"] is None:  # Table I: the experiments its sweep config sweeps
        lay["methods"] = sweep_columns("table1")
    dirs = [Path(d) for d in ([sweep_dir] if isinstance(sweep_dir, (str, Path)) else sweep_dir)]
    if not dirs:
        raise ValueError("no sweep folder given")
    for d in dirs:
        if not (d.is_dir() or (d.is_file() and d.suffix == ".json")):
            raise FileNotFoundError(f"{d} is neither a sweep folder nor a table JSON file")
    cells, aside = load_cells_and_aside(dirs)
    if layout == "robustness":  # merged folders may hold other methods: keep baselines and mechanisms
        cells = [
            c for c in cells if method_of(c) in lay["methods"] or (c.get("mechanism") or "none") != "none"
        ]
    if layout == "pretrained":  # merged with Table I's folders: the study's rows (every EfficientNet
        # experiment and its overlays, `all_effnet_imagenet` too) and the two baselines
        cells = [c for c in cells if method_of(c) in lay["methods"] or "effnet" in method_of(c)]
    tasks = lay["tasks"] or [t for t in TASKS if any(c["task"] == t for c in cells)] or list(TASKS[:1])
    rows = reduce(cells, methods=list(lay["methods"]), tasks=tasks)
    cap = caption(cells, rows)
    if aside:  # shown apart, never averaged in (a changed budget, lr, image size, ...)
        cap += (
            " Not mixed in (trained with another recipe than their row's): "
            + "; ".join(
                f"{method_of(c)} {c['task']} seed {c['seed']} ({c.get('max_steps', '?')} steps)"
                for c in aside
            )
            + "."
        )
    out = Path(out or (dirs[0] if dirs[0].is_dir() else dirs[0].parent))
    out.mkdir(parents=True, exist_ok=True)
    stem = lay["stem"]
    comps = comparisons(cells) if layout == "table1" else []
    at = horizon_rows(cells, list(dict.fromkeys(r["method"] for r in rows)))
    per_cell = compute_markdown(cells, lay["methods"]) if layout == "table1" else ""
    atomic_write_text(out / f"{stem}.md", to_markdown(rows, cap, lay["title"], comps, at, per_cell))
    atomic_write_text(out / f"{stem}.csv", to_csv(rows))
    atomic_write_text(out / f"{stem}.tex", to_latex(rows, cap))
    records = [{k: v for k, v in c.items() if k != "traceback"} for c in cells]  # the archive (see above)
    other = [{k: v for k, v in c.items() if k != "traceback"} for c in aside]
    atomic_write_text(
        out / f"{stem}.json",
        json.dumps(
            {
                "layout": layout,
                "caption": cap,
                "rows": rows,
                "comparisons": comps,
                **({"rows_at": at} if at else {}),  # absent without extra horizons (archives unchanged)
                "cells": records,
                "other_recipe": other,
            },  # fmt: skip
            indent=1,
        ),
    )
    methods = list(dict.fromkeys(r["method"] for r in rows))
    plot_table(rows, methods, VIEWS, tasks, out / f"{stem}.png", cap)
    return {"rows": rows, "caption": cap, "out": str(out), "n_cells": len(cells), "stem": stem,
            "comparisons": comps}  # fmt: skip


class TableCallback(Callback):
    """Hydra callback (conf/sweep/table1.yaml): the table of the sweep folder when a multirun ends."""

    def __init__(self, layout: str = "table1") -> None:
        if layout not in LAYOUTS:
            raise ValueError(f"layout {layout!r} is not one of {sorted(LAYOUTS)}")
        self.layout = layout

    def on_multirun_end(self, config, **kwargs) -> None:
        res = build_table(config.hydra.sweep.dir, layout=self.layout)
        print(f"table of {res['n_cells']} cells -> {res['out']}/{res['stem']}.md")


@cli
def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m vil.table", description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", nargs="+", help="sweep folders or table JSON files; several are merged")
    ap.add_argument("--out", default=None, help="folder for the files (default: the first sweep folder)")
    ap.add_argument("--layout", default="table1", choices=sorted(LAYOUTS))
    a = ap.parse_args(argv)
    res = build_table(a.sweep_dir, a.out, a.layout)
    print(Path(res["out"], f"{res['stem']}.md").read_text())


if __name__ == "__main__":
    main()
