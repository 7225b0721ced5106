"""Evaluation conditions, each resolved once, where it is built, to its viewpoint config and camera path.
A condition name is an option of `conf/viewpoint/` (same, symmetric, novel, orbit, wobble, ...), used as
written; `parametric`, the eval config's ad-hoc `viewpoint` node, labelled by its pose
(`parametric_az-50_el40_d1.1`); `grid`, every point of the grid around the run's training view (default
azimuth 0, ±15, ±30, ±45, ±60, ±90°, elevation ±15°, distance ±20 %); or `grid/<point>`, one point at
any offset: `grid/az+20`, `grid/el-10`, `grid/dist+0.1` (1.1 x the training distance) or `grid/dist1.2`,
the axes also spelt out (`grid/azimuth+20`). Each resolves to a viewpoint config (vil.sim.viewpoints'
schema) and the camera path rendered from it (`Condition.path`). User guide: docs/evaluation.md
(Conditions)."""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from vil.core.errors import ConfigError
from vil.sim import CameraPath
from vil.sim.viewpoints import load_viewpoint, path_from_config

__all__ = [
    "Condition",
    "default_grid",
    "GRID_FORMS",
    "expand_conditions",
    "grid_point",
    "grid_points",
    "grid_summary",
    "parametric_condition",
    "parse_grid_point",
]


def default_grid() -> dict[str, list[float]]:
    """The evaluation grid of `conf/eval.yaml` (`grid`: offsets from the training view; distance in
    fractions of its distance), its one source."""
    from vil.core.config import compose, to_dict

    return to_dict(compose("eval").grid)


AXES = ("azimuth", "elevation", "distance")
PARAMETRIC = "parametric"  # the condition name of the ad-hoc view (the eval config's `viewpoint` node)
GRID_FORMS = (
    "grid/az<+-deg> (e.g. grid/az+20)",
    "grid/el<+-deg> (e.g. grid/el-10)",
    "grid/dist<+-fraction> (e.g. grid/dist+0.1: 1.1 x the training distance)",
    "grid/dist<scale> (e.g. grid/dist1.2)",
)
# grid/<axis><sign><number>
_POINT = re.compile(r"^(azimuth|elevation|distance|az|el|dist)([+-]?)(\d+(?:\.\d*)?|\.\d+)$")
_PREFIX = {"az": "azimuth", "el": "elevation", "dist": "distance", **{a: a for a in AXES}}


@dataclass
class Condition:
    label: str  # output folder and table label: "same", "grid/az+15", "orbit"
    viewpoint: dict[str, Any]  # a conf/viewpoint-style dict, as configured (metrics.json's viewpoint_config)
    path: CameraPath  # the camera rendered: `viewpoint` resolved (path_from_config), named `camera`
    group: str = "view"  # "view" | "grid" | "dynamic"
    axis: str | None = None  # grid axis
    offset: float | None = None  # grid offset (deg, or fraction of the distance)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def camera(self) -> str:
        """The evaluated camera's name in the simulation (a MuJoCo identifier)."""
        return self.path.base.name


def _label(axis: str, v: float) -> str:
    if axis == "distance":
        return f"dist{1 + v:g}"  # the scale of the training distance: dist0.8, dist1.2
    sign = "+" if v > 0 else ("-" if v < 0 else "")
    return f"{'az' if axis == 'azimuth' else 'el'}{sign}{abs(v):g}"


def _camera_name(label: str) -> str:
    """A MuJoCo camera name (an identifier) for a label: grid/az+15 -> grid_azp15."""
    return label.replace("/", "_").replace("+", "p").replace("-", "m").replace(".", "_")


def grid_point(train_view: Mapping[str, Any], axis: str, v: float) -> Condition:
    """One grid point: `train_view` (the run's viewpoint config) displaced by `v` along `axis`
    (azimuth / elevation in degrees, distance as a fraction of its distance: -0.2 = 0.8 x)."""
    if axis not in AXES:
        raise ConfigError(f"unknown grid axis {axis!r}; valid axes: {list(AXES)}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"grid offset {axis}={v} is not finite")
    if axis == "distance" and v <= -1:
        raise ConfigError(f"grid offset distance={v:+g} leaves no distance (1 + offset must be > 0)")
    if axis != "azimuth" and v == 0:
        axis = "azimuth"  # zero offset on any axis is the training view itself, the azimuth axis' 0
    label = _label(axis, v)
    vp = copy.deepcopy(dict(train_view))
    vp.pop("motion", None)
    off = dict(vp.pop("offset", None) or {})
    if axis == "distance":
        off["distance_scale"] = off.get("distance_scale", 1.0) * (1 + v)
    else:
        off[axis] = off.get(axis, 0.0) + v
    vp.update(name=_camera_name(f"grid/{label}"), offset=off)
    return Condition(f"grid/{label}", vp, path_from_config(vp), "grid", axis, v)


def grid_points(
    train_view: Mapping[str, Any], grid: Mapping[str, Sequence[float]] | None = None
) -> list[Condition]:
    """The grid around `train_view` (the run's viewpoint config); azimuth 0 is the training view itself."""
    grid = dict(default_grid() if grid is None else grid)
    bad = set(grid) - set(AXES)
    if bad:
        raise ConfigError(f"unknown grid axes {sorted(bad)}; valid axes: {list(AXES)}")
    out = []
    for axis in AXES:
        for v in grid.get(axis, []):
            if axis != "azimuth" and float(v) == 0:
                continue  # the training view is the azimuth axis' 0
            out.append(grid_point(train_view, axis, v))
    return out


def parse_grid_point(name: str) -> tuple[str, float]:
    """`grid/<point>` -> (axis, offset): grid/az+20 -> (azimuth, 20), grid/el-10 -> (elevation, -10),
    grid/dist+0.1 -> (distance, 0.1) and grid/dist1.2 -> (distance, 0.2) (an unsigned distance is the
    scale the grid's labels write). Raises ValueError naming the bad value and the valid forms."""
    spec = name[len("grid/") :] if name.startswith("grid/") else name
    m = _POINT.match(spec)
    if not m:
        prefix = next((p for p in sorted(_PREFIX, key=len, reverse=True) if spec.startswith(p)), None)
        if prefix:
            why = f"{spec[len(prefix) :]!r} is not a number (a sign and digits, e.g. +20, -0.1)"
        else:
            axis = re.split(r"[+\-\d.]", spec, maxsplit=1)[0]
            why = f"{axis!r} is not a grid axis (az, el, dist)"
        raise ConfigError(f"malformed grid point {name!r}: {why}; valid forms: {', '.join(GRID_FORMS)}")
    prefix, sign, num = m.groups()
    value = float(num)
    if _PREFIX[prefix] == "distance" and not sign:  # a scale of the training distance
        if value <= 0:
            raise ConfigError(f"grid point {name!r}: distance scale {value:g} must be > 0")
        return "distance", round(value - 1, 12)  # dist1.3 -> 0.3, not 0.30000000000000004
    return _PREFIX[prefix], -value if sign == "-" else value


def _num(x: float) -> str:
    x = float(x)
    return f"{0.0 if x == 0 else x:g}"  # no "-0"


def parametric_condition(view: Mapping[str, Any]) -> Condition:
    """The ad-hoc view `view` (a conf/viewpoint-style dict, e.g. the eval config's `viewpoint` node),
    labelled by its pose so that different views get different result folders:
    parametric_az<deg>_el<deg>_d<m>, then _fov<deg> / _roll<deg> / _t<x>_<y>_<z> where they differ from
    the schema's defaults (vil.sim.viewpoints: fovy 78, roll 0, target the table centre (0, 0.6, 0)),
    and _<kind> for a moving camera. The pose is resolved as the episode will use it (position or
    azimuth/elevation/distance, then `offset`), so a bad view fails here with the schema's error."""
    view = copy.deepcopy(dict(view))
    path = path_from_config({**view, "name": view.get("name") or PARAMETRIC})
    vp = path.base
    parts = [PARAMETRIC, f"az{_num(vp.azimuth)}", f"el{_num(vp.elevation)}", f"d{_num(vp.distance)}"]
    if vp.fovy != 78.0:
        parts.append(f"fov{_num(vp.fovy)}")
    if vp.roll != 0.0:
        parts.append(f"roll{_num(vp.roll)}")
    if tuple(vp.target) != (0.0, 0.6, 0.0):
        parts.append("t" + "_".join(_num(t) for t in vp.target))
    motion = view.get("motion")
    if motion:
        parts.append(str(dict(motion).get("kind", "static")))
    label = "_".join(parts)
    view["name"] = _camera_name(label)
    path = replace(path, base=replace(vp, name=view["name"]))  # the camera named by its pose
    return Condition(label, view, path, "dynamic" if motion else "view", meta={"pose": vp.to_dict()})


def expand_conditions(
    names: Sequence[str],
    train_view: Mapping[str, Any],
    grid: Mapping[str, Sequence[float]] | None = None,
    adhoc: Mapping[str, Any] | None = None,
) -> list[Condition]:
    """Conditions from their names (module docstring). `adhoc` is the view `parametric` stands for
    (the evaluator's `adhoc`, the eval config's `viewpoint` node); None: conf/viewpoint/parametric.yaml
    as written."""
    from vil.core.config import group_options

    points = {c.label: c for c in grid_points(train_view, grid)}
    out: list[Condition] = []
    for name in names:
        name = str(name)
        if name == "grid":
            out.extend(points.values())
        elif name.startswith("grid/"):
            axis, v = parse_grid_point(name)
            pt = grid_point(train_view, axis, v)
            out.append(points.get(pt.label, pt))
        elif name == PARAMETRIC:
            out.append(parametric_condition(load_viewpoint(PARAMETRIC) if adhoc is None else adhoc))
        elif name in group_options("viewpoint"):
            vp = load_viewpoint(name)
            out.append(Condition(name, vp, path_from_config(vp), "dynamic" if vp.get("motion") else "view"))
        else:
            raise ConfigError(
                f"unknown evaluation condition {name!r}; valid: {group_options('viewpoint')} "
                "(conf/viewpoint options; 'parametric' is the ad-hoc view viewpoint.azimuth=... "
                "viewpoint.elevation=... viewpoint.distance=...), 'grid', or one grid point: "
                f"{', '.join(GRID_FORMS)}"
            )
    labels = [c.label for c in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ConfigError(f"evaluation conditions listed twice: {dup}")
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
