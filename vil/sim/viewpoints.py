"""Viewpoints from config, checked against one schema and converted to a `Viewpoint` or `CameraPath`.
`load_viewpoint` takes a `conf/viewpoint/` option or its dict and `path_from_config` converts it. The
schema: `name` (camera name, dataset key, table label); `position: [x, y, z]` or `azimuth` / `elevation`
/ `distance` (deg, deg, m) around `target` (default the table centre (0, 0.6, 0)), one of the two
required; `fovy` (vertical, deg, default 78); `roll` (about the optical axis, deg, default 0); `offset`
({azimuth, elevation, roll, fovy, distance_scale}, applied after the above); `motion` (null or {kind:
orbit|wobble|static, ...}: a camera that moves during an episode). User guide: docs/configs.md
(viewpoint parameters)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from vil.core.config import group_option
from vil.core.errors import ConfigError

from .cameras import CameraPath, Viewpoint, make_path

KEYS = {
    "name",
    "position",
    "target",
    "azimuth",
    "elevation",
    "distance",
    "fovy",
    "roll",
    "offset",
    "motion",
    "description",
    "real",
}


def load_viewpoint(viewpoint: str | dict[str, Any]) -> dict[str, Any]:
    """A viewpoint config: a dict as it is, or the name of a `conf/viewpoint/` option."""
    if isinstance(viewpoint, dict):
        return viewpoint
    return group_option("viewpoint", viewpoint)


def viewpoint_from_config(cfg: Mapping[str, Any]) -> Viewpoint:
    cfg = dict(cfg)
    bad = set(cfg) - KEYS
    if bad:
        raise ConfigError(f"viewpoint config has unknown keys {sorted(bad)}; valid keys: {sorted(KEYS)}")
    name = cfg.get("name")
    if not name:
        raise ConfigError("viewpoint config needs a 'name'")
    if cfg.get("real"):
        raise ConfigError(f"viewpoint {name!r} is a real camera (real: true): it has no simulated pose")
    target = tuple(float(v) for v in (cfg.get("target") or (0.0, 0.6, 0.0)))
    fovy, roll = float(cfg.get("fovy", 78.0)), float(cfg.get("roll", 0.0))
    if not 1.0 <= fovy <= 170.0:
        raise ConfigError(f"viewpoint {name!r}: fovy={fovy} is outside [1, 170] degrees")
    if cfg.get("position") is not None:
        vp = Viewpoint.from_position(name, cfg["position"], target, fovy, roll)
    else:
        missing = [k for k in ("azimuth", "elevation", "distance") if cfg.get(k) is None]
        if missing:
            raise ConfigError(
                f"viewpoint {name!r} needs 'position' or all of azimuth/elevation/distance; missing {missing}"
            )
        if float(cfg["distance"]) <= 0:
            raise ConfigError(f"viewpoint {name!r}: distance must be > 0, got {cfg['distance']}")
        vp = Viewpoint(
            name, target, float(cfg["azimuth"]), float(cfg["elevation"]), float(cfg["distance"]), fovy, roll
        )
    if cfg.get("offset"):
        vp = vp.offset(**{k: float(v) for k, v in dict(cfg["offset"]).items()})
    return vp


def path_from_config(cfg: Mapping[str, Any]) -> CameraPath:
    vp = viewpoint_from_config(cfg)
    motion = cfg.get("motion")
    return make_path(vp, dict(motion) if motion else None)
