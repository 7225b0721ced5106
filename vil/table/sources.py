"""A table's cells: every cell's `result.json` of sweep folders, or the records a table JSON keeps.
`load_cells` / `merge_sources` merge the cells of several sources, the first that finished a cell
winning, so that a row never mixes training recipes. A table JSON keeps every cell's record (without
tracebacks), so it is an archive to pass where a sweep folder goes when the cells' folders are gone (a
purged cluster scratch, another machine); JSON files written before they kept records are read back from
their rows, exactly where a row holds a single seed, and their cells carry no timings (`untimed`). User
guide: docs/sweeps.md (The table)."""

from __future__ import annotations

import functools
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vil.cells.cell import RESULT
from vil.core.config import compose
from vil.core.errors import BadFileError
from vil.core.io import read_json
from vil.training.runs import FEATURE_STATS_VERSION, SUPERSEDED


def method_of(cell: dict[str, Any]) -> str:
    """The table row of a cell: its experiment plus its mechanism tag (`act+plucker`)."""
    return str(cell.get("method") or cell["experiment"])


@functools.cache
def _shares_a_trunk(method: str) -> bool:
    """Does the method's encoder run one trunk for every camera (`act`: one ResNet18)?"""
    exp, _, mech = method.partition("+")
    try:
        cfg = compose("train", [f"experiment={exp}", *([f"mechanism={mech}"] if mech else [])])
    except Exception:  # noqa: BLE001 - a method no longer in conf/ (an archived row): not known to share
        return False
    return bool(cfg.encoder.get("shared"))


def predates_feature_stats_fix(cell: Mapping[str, Any]) -> bool:
    """Was the cell trained with version-1 feature statistics (a shared trunk standardising every camera
    with its first camera's statistics)? Cells recorded before the version was kept: by their method."""
    v = cell.get("feature_stats_version")
    if v is not None:
        return int(v) < FEATURE_STATS_VERSION
    return _shares_a_trunk(method_of(cell))


def _cells_of_table_json(path: Path) -> list[dict[str, Any]]:
    """The cells a table JSON holds: its records, or (older files) what its rows say of each cell."""
    try:
        t = read_json(path, "pass a table.json written by vil table")
    except BadFileError as e:
        raise BadFileError(f"{path} is not a table JSON written by vil.table: {e}") from None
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
    cap = read_json(table_json).get("caption", "")
    m = re.search(
        r"Compute recorded by the done cells: ([\d.]+) h training, ([\d.]+) h data set-up and feature "
        r"caches, ([\d.]+) h evaluation",
        cap,
    )
    return dict(zip(("train", "setup", "eval"), map(float, m.groups()), strict=True)) if m else None


RECIPE_FIELDS = ("preset", "image_hw", "max_steps", "precision")


def same_recipe(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Were two cells trained the same way but for the seed? By their `recipe` hashes when both have
    one (vil.training.runs.resolve_run), else by what both recorded of preset, image size, steps, precision."""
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
    """(kept, set aside) cells of the sources (see `merge_sources`); a folder's cells are named
    `<folder>/<cell>` when there are several sources."""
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
            continue  # cells of an older training config, kept aside (vil.training.runs.supersede)
        try:
            r = read_json(f)
        except ValueError:
            continue  # a cell being written by a running job
        r["cell_dir"] = str(f.parent.relative_to(sweep_dir))
        if (f.parent / "logs").is_dir():  # how many times training started (killed ones included)
            r["log_attempts"] = sum(1 for _ in (f.parent / "logs").glob("attempt*"))
        for view, e in (r.get("eval") or {}).items():  # results written before they kept the outcomes
            m = f.parent / "eval" / view / "metrics.json"
            if e.get("outcomes") is None and m.exists():
                res = read_json(m)
                if res.get("episodes") and len(res["episodes"]) == e.get("n"):
                    eps = sorted(res["episodes"], key=lambda x: x["seed"])
                    e["outcomes"] = [int(bool(x["success"])) for x in eps]
                    e["seeds"] = (res.get("protocol") or {}).get("seeds")
        run_metrics = f.parent / "metrics.json"  # the cell's own run: fills figures older results lack
        if r.get("train") is not None and "setup_seconds" not in r["train"] and run_metrics.exists():
            r["train"]["setup_seconds"] = read_json(run_metrics).get("setup_seconds")
        cells.append(r)
    return cells
