"""Camera models: parametric exocentric viewpoints, camera paths over time, projection.
A viewpoint is a target seen from (azimuth, elevation, distance) with a vertical field of view and a
roll about the optical axis: azimuth 0 looks from the front of the table (-y) towards +y, positive
azimuth moves the camera towards +x, elevation 90 is straight down. The orientation follows MuJoCo's
`targetbody` convention (image x axis = world-up × backward axis), so the authors' `targetbody` cameras
are reproduced exactly, with roll applied on top; every exocentric camera is compiled as a fixed world
camera whose pose vil writes, which makes roll, arbitrary targets and cameras that move during an
episode possible. User guide: docs/configs.md (viewpoint parameters)."""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from vil.core.errors import ConfigError

__all__ = [
    "Viewpoint",
    "CameraPath",
    "StaticPath",
    "OrbitPath",
    "WobblePath",
    "make_path",
    "look_at",
    "mat_to_quat",
    "project",
    "intrinsics",
    "named_viewpoints",
]


def look_at(pos: np.ndarray, target: np.ndarray, roll_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world rotation (columns: image right, image up, backward) aiming `pos` at `target`.

    Reproduces mj_camlight's targetbody frame, including its fallback for a camera straight above
    the target (x axis = world x).
    """
    z = np.asarray(pos, float) - np.asarray(target, float)
    nz = np.linalg.norm(z)
    if nz < 1e-12:
        raise ConfigError("camera position coincides with its target")
    z = z / nz
    x = np.cross([0.0, 0.0, 1.0], z)
    nx = np.linalg.norm(x)
    x = x / nx if nx > 1e-10 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    y /= np.linalg.norm(y)
    if roll_deg:
        r = math.radians(roll_deg)
        x, y = math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y
    return np.stack([x, y, z], axis=1)


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    """Rotation matrix → unit quaternion (w, x, y, z), MuJoCo's convention."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat, dtype=np.float64).reshape(9))
    return q


def intrinsics(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """Pinhole matrix K of a MuJoCo camera (square pixels, principal point at the image centre)."""
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    return np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])


def project(
    points: np.ndarray, cam_pos: np.ndarray, cam_mat: np.ndarray, fovy_deg: float, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) → pixel coordinates (N, 2) as (col, row) with row 0 at the top, and depth (N,).

    `cam_mat` is the camera-to-world rotation (MuJoCo's `cam_xmat`); the camera looks along its -z.
    """
    p = (np.asarray(points, float) - cam_pos) @ cam_mat  # (N, 3) in the camera frame
    depth = -p[:, 2]
    K = intrinsics(fovy_deg, height, width)
    with np.errstate(divide="ignore", invalid="ignore"):
        col = K[0, 2] + K[0, 0] * p[:, 0] / depth
        row = K[1, 2] - K[1, 1] * p[:, 1] / depth
    return np.stack([col, row], axis=1), depth


@dataclass(frozen=True)
class Viewpoint:
    """A world-fixed camera pose in spherical coordinates around `target` (degrees, metres)."""

    name: str
    target: tuple[float, float, float] = (0.0, 0.6, 0.0)
    azimuth: float = 0.0
    elevation: float = 45.0
    distance: float = 1.0
    fovy: float = 78.0
    roll: float = 0.0

    @staticmethod
    def from_position(
        name: str, position, target=(0.0, 0.6, 0.0), fovy: float = 78.0, roll: float = 0.0
    ) -> Viewpoint:
        off = np.asarray(position, float) - np.asarray(target, float)
        dist = float(np.linalg.norm(off))
        if dist < 1e-9:
            raise ConfigError(f"viewpoint {name!r}: position equals target {tuple(target)}")
        el = math.degrees(math.asin(np.clip(off[2] / dist, -1, 1)))
        horiz = math.hypot(off[0], off[1])
        az = math.degrees(math.atan2(off[0], -off[1])) if horiz > 1e-9 else 0.0
        return Viewpoint(name, tuple(float(t) for t in target), az, el, dist, float(fovy), float(roll))

    @property
    def position(self) -> np.ndarray:
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        d = np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])
        return np.asarray(self.target, float) + self.distance * d

    @property
    def rotation(self) -> np.ndarray:
        return look_at(self.position, np.asarray(self.target, float), self.roll)

    @property
    def quat(self) -> np.ndarray:
        return mat_to_quat(self.rotation)

    def offset(self, **deltas: float) -> Viewpoint:
        """A viewpoint displaced from this one: azimuth/elevation/roll/fovy added, distance scaled
        by `distance_scale`."""
        scale = deltas.pop("distance_scale", 1.0)
        kw = {k: getattr(self, k) + v for k, v in deltas.items()}
        return replace(self, distance=self.distance * scale, **kw)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["position"] = [float(v) for v in self.position]
        d["quat"] = [float(v) for v in self.quat]
        d["target"] = list(self.target)
        return d


# The authors' cameras (the VIL authors' code), all aimed at the table body at (0, 0.6, 0): the paper's
# three views, i.e. the `viewpoint` options same (`left`), symmetric (`right`) and novel (`top`) of
# conf/viewpoint/, their one source. Every simulated scene has them as named cameras.
PAPER_VIEW_OPTIONS = ("same", "symmetric", "novel")


@functools.cache
def named_viewpoints() -> dict[str, Viewpoint]:
    """{camera name: Viewpoint} of the paper's three views, from their viewpoint configs."""
    from vil.core.config import group_option

    out = {}
    for option in PAPER_VIEW_OPTIONS:
        c = group_option("viewpoint", option)
        out[c["name"]] = Viewpoint.from_position(
            c["name"], c["position"], tuple(float(v) for v in c["target"]), float(c["fovy"]), float(c["roll"])
        )
    return out


def __getattr__(name: str):  # NAMED_VIEWPOINTS: read from the configs on first use, not at import
    if name == "NAMED_VIEWPOINTS":
        return dict(named_viewpoints())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ----------------------------------------------------------------------------------------------
# Camera paths: the pose of a camera as a function of the control step.


@dataclass(frozen=True)
class CameraPath:
    """Maps a control step t (0..horizon) to the viewpoint rendered at t."""

    base: Viewpoint

    def at(self, t: int) -> Viewpoint:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def dynamic(self) -> bool:
        return True

    def describe(self) -> dict[str, Any]:
        d = {"kind": type(self).__name__, "base": self.base.to_dict()}
        d.update({k: v for k, v in asdict(self).items() if k != "base"})
        return d


@dataclass(frozen=True)
class StaticPath(CameraPath):
    def at(self, t: int) -> Viewpoint:
        return self.base

    @property
    def dynamic(self) -> bool:
        return False


@dataclass(frozen=True)
class OrbitPath(CameraPath):
    """Azimuth swept sinusoidally: base.azimuth + amplitude·sin(2π t / period), t in control steps.

    With period = 2·horizon the camera sweeps from the base view to +amplitude and back over an
    episode; with period = horizon it visits +amplitude and -amplitude.
    """

    amplitude: float = 30.0
    period: float = 400.0

    def at(self, t: int) -> Viewpoint:
        return self.base.offset(azimuth=self.amplitude * math.sin(2 * math.pi * t / self.period))


@dataclass(frozen=True)
class WobblePath(CameraPath):
    """A seeded hand-held wobble: smooth band-limited noise on azimuth, elevation, roll, distance and
    target (sum of `n_components` sinusoids with random frequencies up to `max_hz` and phases).
    Amplitudes are the standard deviations of each perturbation."""

    seed: int = 0
    azimuth_std: float = 5.0
    elevation_std: float = 3.0
    roll_std: float = 2.0
    distance_std: float = 0.03  # fraction of the base distance
    target_std: float = 0.01  # metres
    max_hz: float = 0.5
    n_components: int = 4
    dt: float = 0.02
    _coef: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        rng = np.random.default_rng(self.seed)
        n = self.n_components
        freqs = rng.uniform(0.05, self.max_hz, size=(7, n))
        phases = rng.uniform(0, 2 * math.pi, size=(7, n))
        # sum of n unit sinusoids has variance n/2: normalise to unit std
        object.__setattr__(self, "_coef", (freqs, phases, math.sqrt(2.0 / n)))

    def _noise(self, t: int) -> np.ndarray:
        freqs, phases, norm = self._coef
        return norm * np.sin(2 * math.pi * freqs * t * self.dt + phases).sum(axis=1)

    def at(self, t: int) -> Viewpoint:
        n = self._noise(t)
        target = np.asarray(self.base.target) + self.target_std * n[4:7]
        return replace(
            self.base,
            azimuth=self.base.azimuth + self.azimuth_std * n[0],
            elevation=self.base.elevation + self.elevation_std * n[1],
            roll=self.base.roll + self.roll_std * n[2],
            distance=self.base.distance * (1 + self.distance_std * n[3]),
            target=tuple(float(v) for v in target),
        )

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d.pop("_coef", None)
        return d


PATHS = {"static": StaticPath, "orbit": OrbitPath, "wobble": WobblePath}


def make_path(base: Viewpoint, motion: dict[str, Any] | None) -> CameraPath:
    """Build a camera path from a config dict `{kind: static|orbit|wobble, ...params}`."""
    if not motion:
        return StaticPath(base)
    motion = dict(motion)
    kind = motion.pop("kind", "static")
    if kind not in PATHS:
        raise ConfigError(f"unknown camera motion kind {kind!r}; valid: {sorted(PATHS)}")
    return PATHS[kind](base, **motion)
