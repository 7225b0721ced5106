"""Multi-viewpoint training data (the paper's future work): extra exocentric views, none near a test view.
`data.train_views` lists offsets from the training view in the grid's labels (`az-45`, `el+15`,
`dist1.2`; vil.evaluate.conditions); collection records each as an extra camera `mv_<label>`, and
training feeds the exocentric slot the training view or one of them at random per sample. A view whose
optical axis is within `min_test_separation_deg` (15) of a test view (`symmetric` = `right`, `novel` =
`top`) is refused at collection and at training, so the test views never leak. User guide:
docs/configs.md (`data`, `mechanism`)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vil.core.errors import ConfigError

__all__ = ["extra_views", "axis_separation_deg", "check_separation", "camera_name"]

_LABEL = re.compile(r"^(?:(az|el)([+-]\d+(?:\.\d+)?)|dist(\d+(?:\.\d+)?))$")


def camera_name(label: str) -> str:
    return "mv_" + label.replace("+", "p").replace("-", "m").replace(".", "_")


def extra_views(train_view: Mapping[str, Any], labels: Sequence[str]) -> dict[str, dict[str, Any]]:
    """camera name -> viewpoint config for each offset label, relative to `train_view`."""
    out = {}
    for label in labels:
        m = _LABEL.match(str(label))
        if not m:
            raise ConfigError(
                f"bad training-view offset {label!r}; use az<+|-deg>, el<+|-deg> or dist<scale>, "
                "e.g. az-45, el+15, dist1.2"
            )
        vp = {k: v for k, v in dict(train_view).items() if k != "motion"}
        off = dict(vp.pop("offset", None) or {})
        if m.group(3):
            off["distance_scale"] = off.get("distance_scale", 1.0) * float(m.group(3))
        else:
            axis = "azimuth" if m.group(1) == "az" else "elevation"
            off[axis] = off.get(axis, 0.0) + float(m.group(2))
        vp.update(name=camera_name(str(label)), offset=off)
        out[vp["name"]] = vp
    return out


def axis_separation_deg(a, b) -> float:
    """Angle between the optical axes of two viewpoints (`Viewpoint`s)."""
    fa, fb = -a.rotation[:, 2], -b.rotation[:, 2]  # cameras look along their -z
    return math.degrees(math.acos(float(np.clip(fa @ fb, -1.0, 1.0))))


def check_separation(
    views: Mapping[str, Mapping[str, Any]], test_views: Sequence[str], min_deg: float = 15.0
) -> dict[str, dict[str, float]]:
    """Refuse any training view within `min_deg` of a test view; returns every separation (deg)."""
    from vil.sim.viewpoints import load_viewpoint, viewpoint_from_config

    tests = {t: viewpoint_from_config(load_viewpoint(t)) for t in test_views}
    seps: dict[str, dict[str, float]] = {}
    for name, cfg in views.items():
        vp = viewpoint_from_config(cfg)
        seps[name] = {t: axis_separation_deg(vp, tv) for t, tv in tests.items()}
        close = {t: round(d, 1) for t, d in seps[name].items() if d < min_deg}
        if close:
            raise ConfigError(
                f"training view {name!r} is within {min_deg:g} deg of test view(s) {close} (deg); "
                "multi-view training must not see the test views: choose offsets away from them"
            )
    return seps


def training_slots(
    data: Mapping[str, Any],
    train_view: Mapping[str, Any],
    cameras: Sequence[str],
    exocentric: str | None,
    val_exocentric: str | None = None,
) -> tuple[dict[str, Any], dict[str, str]]:
    """(training slots, validation slots) of a policy's cameras: each slot reads its own camera; with
    multi-view data (`data.train_views`) the exocentric slot samples every training view, checked to
    stay `min_test_separation_deg` from the test views; `val_exocentric` (`loader.val_exocentric`,
    opt-in: the authors' leaky protocol) validates the exocentric slot on another camera."""
    slots: dict[str, Any] = {c: c for c in cameras}
    val_slots: dict[str, str] = dict(slots)
    if data.get("train_views") and exocentric:
        extra = extra_views(train_view, list(data["train_views"]))
        check_separation(
            {exocentric: dict(train_view), **extra},
            list(data.get("test_views") or ["symmetric", "novel"]),
            float(data.get("min_test_separation_deg", 15.0)),
        )
        slots[exocentric] = [exocentric, *(camera_name(v) for v in data["train_views"])]
    if val_exocentric and exocentric:
        val_slots[exocentric] = str(val_exocentric)
    return slots, val_slots
