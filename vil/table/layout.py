"""What a table shows. The grid (tasks, viewpoints) and the paper's Table I numbers are fixed here; which
methods are rows, with which labels, on which tasks, with which paired comparisons and into which files
is the sweep config's (`conf/sweep/<layout>.yaml`: `sweep.table`, `sweep.labels`), composed by Hydra
(`vil.core.config.compose`) and read by `table_layout`. A study's rows live in its sweep config, so a new
study or a new row changes a YAML file, not this package.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from fnmatch import fnmatchcase

from omegaconf import OmegaConf

from vil.core.config import compose, group_options, sweep_columns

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


def paper_value(task: str, method: str, view: str) -> float | None:
    return PAPER.get((task, view), {}).get(method)


@dataclass(frozen=True)
class Layout:
    """One sweep config's table (`sweep.table` of `conf/sweep/<name>.yaml`)."""

    name: str
    stem: str  # the files: <stem>.md / .csv / .tex / .json / .png
    title: str
    rows: tuple[str, ...]  # the methods shown whether measured or not, in the table's order
    others: tuple[str, ...]  # fnmatch patterns: further methods shown where the folders hold them
    tasks: tuple[str, ...] | None  # None: the tasks the folders hold
    labels: Mapping[str, str]  # method -> its label (`sweep.labels`); a method without one: its name
    comparisons: tuple[tuple[str, str], ...]  # paired comparisons, (a, b)
    compute: bool  # the per-cell compute section

    def shows(self, method: str) -> bool:
        """Is the method a row of this table (one of `rows`, or matched by `others`)?"""
        return method in self.rows or any(fnmatchcase(method, p) for p in self.others)

    def label(self, method: str) -> str:
        return self.labels.get(method, method)


def layouts() -> list[str]:
    """The layouts there are: the sweep configs (each one extends Table I's, so each has a table)."""
    return group_options("sweep")


@functools.cache
def table_layout(name: str) -> Layout:
    """The table of `conf/sweep/<name>.yaml` as Hydra composes it. Rows left null are the experiments
    the sweep sweeps (`vil.core.config.sweep_columns`), as Table I's are."""
    if name not in layouts():
        raise ValueError(f"unknown layout {name!r}; valid layouts (conf/sweep/): {layouts()}")
    sweep = compose("train", [f"+sweep={name}"], with_hydra=True).sweep
    if sweep.get("table") is None:
        raise ValueError(
            f"conf/sweep/{name}.yaml has no `sweep.table` (stem, title, rows, ...): see table1.yaml"
        )
    t = OmegaConf.to_container(sweep.table, resolve=True)
    rows = t.get("rows")
    return Layout(
        name=name,
        stem=str(t["stem"]),
        title=str(t["title"]),
        rows=tuple(sweep_columns(name) if rows is None else map(str, rows)),
        others=tuple(map(str, t.get("others") or ())),
        tasks=None if t.get("tasks") is None else tuple(map(str, t["tasks"])),
        labels={str(k): str(v) for k, v in (OmegaConf.to_container(sweep.get("labels") or {})).items()},
        comparisons=tuple((str(a), str(b)) for a, b in t.get("comparisons") or ()),
        compute=bool(t.get("compute")),
    )
