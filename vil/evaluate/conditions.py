"""Evaluation conditions: the paper's three views, a viewpoint grid around the training view, and
moving cameras, each resolved to a viewpoint config (`vil.sim.viewpoints` schema).

A condition name is one of
    an option of `conf/viewpoint/` (same, symmetric, novel, orbit, wobble, ...): used as written;
    `grid`: every point of the grid (below), each relative to the *run's training view*;
    `grid/<label>`: one grid point, e.g. grid/az+30, grid/el-15, grid/dist1.2.
The grid's default axes (the evaluation issue): azimuth 0, ±15, ±30, ±45, ±60, ±90 degrees,
elevation ±15 degrees, distance ±20 %.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Condition", "DEFAULT_GRID", "expand_conditions", "grid_points", "grid_summary"]

DEFAULT_GRID: dict[str, list[float]] = {
    "azimuth": [-90, -60, -45, -30, -15, 0, 15, 30, 45, 60, 90],
    "elevation": [-15, 15],
    "distance": [-0.2, 0.2],  # fractions of the training view's distance
}
AXES = ("azimuth", "elevation", "distance")


@dataclass
class Condition:
    label: str  # output folder and table label: "same", "grid/az+15", "orbit"
    viewpoint: dict[str, Any]  # a conf/viewpoint-style dict
    group: str = "view"  # "view" | "grid" | "dynamic"
    axis: str | None = None  # grid axis
    offset: float | None = None  # grid offset (deg, or fraction of the distance)
    meta: dict[str, Any] = field(default_factory=dict)


def _label(axis: str, v: float) -> str:
    if axis == "distance":
        return f"dist{1 + v:.2f}".rstrip("0").rstrip(".")
    sign = "+" if v > 0 else ("-" if v < 0 else "")
    return f"{'az' if axis == 'azimuth' else 'el'}{sign}{abs(v):g}"


def grid_points(
    train_view: Mapping[str, Any], grid: Mapping[str, Sequence[float]] | None = None
) -> list[Condition]:
    """The grid around `train_view` (the run's viewpoint config); azimuth 0 is the training view itself."""
    grid = dict(DEFAULT_GRID if grid is None else grid)
    bad = set(grid) - set(AXES)
    if bad:
        raise ValueError(f"unknown grid axes {sorted(bad)}; valid axes: {list(AXES)}")
    base = copy.deepcopy(dict(train_view))
    base.pop("motion", None)
    out = []
    for axis in AXES:
        for v in grid.get(axis, []):
            v = float(v)
            if axis != "azimuth" and v == 0:
                continue  # the training view is the azimuth axis' 0
            label = _label(axis, v)
            vp = copy.deepcopy(base)
            off = dict(vp.pop("offset", None) or {})
            if axis == "distance":
                off["distance_scale"] = off.get("distance_scale", 1.0) * (1 + v)
            else:
                off[axis] = off.get(axis, 0.0) + v
            vp.update(name=f"grid_{label.replace('+', 'p').replace('-', 'm').replace('.', '_')}", offset=off)
            out.append(Condition(f"grid/{label}", vp, "grid", axis, v))
    return out


def expand_conditions(
    names: Sequence[str], train_view: Mapping[str, Any], grid: Mapping[str, Sequence[float]] | None = None
) -> list[Condition]:
    from vil.config import group_options
    from vil.sim.gym_env import load_viewpoint

    points = {c.label: c for c in grid_points(train_view, grid)}
    out: list[Condition] = []
    for name in names:
        name = str(name)
        if name == "grid":
            out.extend(points.values())
        elif name.startswith("grid/"):
            if name not in points:
                raise ValueError(f"unknown grid point {name!r}; valid: {sorted(points)}")
            out.append(points[name])
        elif name in group_options("viewpoint"):
            vp = load_viewpoint(name)
            out.append(Condition(name, vp, "dynamic" if vp.get("motion") else "view"))
        else:
            raise ValueError(
                f"unknown evaluation condition {name!r}; valid: {group_options('viewpoint')} "
                "(conf/viewpoint options), 'grid', or one grid point 'grid/<label>' "
                f"({', '.join(sorted(points))})"
            )
    labels = [c.label for c in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ValueError(f"evaluation conditions listed twice: {dup}")
    return out


def grid_summary(results: Mapping[str, Mapping[str, Any]], threshold: float = 0.5) -> dict[str, Any]:
    """Success-vs-offset curve of the azimuth axis: normalised area under it (trapezoid over the offsets
    evaluated, divided by their span: 1 = full success everywhere) and, on each side of the training
    view, the first offset whose success rate is below `threshold` (None: never falls below)."""
    az = sorted(
        (r["grid"]["offset"], r["success_rate"]) for r in results.values() if r["grid"]["axis"] == "azimuth"
    )
    out: dict[str, Any] = {"threshold": threshold, "azimuth_curve": az}
    if len(az) >= 2:
        xs, ys = [a for a, _ in az], [s for _, s in az]
        area = sum((xs[i + 1] - xs[i]) * (ys[i + 1] + ys[i]) / 2 for i in range(len(xs) - 1))
        out["auc"] = area / (xs[-1] - xs[0])
        out["auc_span_deg"] = [xs[0], xs[-1]]
    for side, sign in (("positive", 1), ("negative", -1)):
        first = None
        for off, s in sorted(((o, s) for o, s in az if o * sign >= 0), key=lambda p: abs(p[0])):
            if s < threshold:
                first = off
                break
        out[f"first_below_{side}"] = first
    for axis in ("elevation", "distance"):
        out[axis] = sorted(
            (r["grid"]["offset"], r["success_rate"]) for r in results.values() if r["grid"]["axis"] == axis
        )
    return out
