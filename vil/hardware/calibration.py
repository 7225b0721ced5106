"""Per-rig calibration (`conf/calibration/<rig>.yaml`) with a typed schema, and the trigger → gripper map.
The paper's two-point linear calibration: the IR sensor's raw readings with the trigger fully open and
fully closed give a line, on which a reading maps to a jaw width, clipped to the stroke, and to the
normalised gripper command (1 = open, 0 = closed, ALOHA's convention); the `sim` entry is the
simulation's own calibration, whose finger positions vil.sim uses. Two rigid extrinsics tie the trackers
to the tool centre point (TCP, the fingertip midpoint): the marker's (`marker.to_tcp_*`, seen by ArUco)
and the wrist camera's (`wrist_camera.to_tcp_*`, tracked by ORB-SLAM3), since the two trackers'
trajectories of one gripper agree only once both are the TCP's. User guide: docs/hardware.md;
procedures: hardware/README.md."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CameraIntrinsics",
    "MarkerSpec",
    "WristCameraSpec",
    "TriggerCalibration",
    "GripperSpec",
    "RigCalibration",
    "load_calibration",
]


def _need(d: Mapping[str, Any], keys: tuple[str, ...], what: str) -> None:
    missing = [k for k in keys if d.get(k) is None]
    if missing:
        raise ValueError(f"calibration {what}: missing {missing}; required: {list(keys)}")


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # OpenCV k1 k2 p1 p2 k3

    def __post_init__(self):
        if min(self.width, self.height) <= 0 or min(self.fx, self.fy) <= 0:
            raise ValueError(f"camera intrinsics must be positive, got {self}")

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], float)


@dataclass(frozen=True)
class MarkerSpec:
    dictionary: str = "DICT_4X4_50"  # cv2.aruco predefined dictionary
    id: int = 0
    size: float = 0.04  # black square side (m)
    # marker frame -> tool centre point (the fingertip midpoint): translation (m) and rotation (deg, xyz)
    to_tcp_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    to_tcp_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.size <= 0:
            raise ValueError(f"marker size must be > 0 m, got {self.size}")

    def to_tcp(self) -> np.ndarray:
        return _extrinsic(self.to_tcp_xyz, self.to_tcp_rpy_deg, "marker")


def _extrinsic(xyz, rpy_deg, what: str) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    xyz, rpy = np.asarray(xyz, float), np.asarray(rpy_deg, float)
    if xyz.shape != (3,) or rpy.shape != (3,) or not np.isfinite(np.r_[xyz, rpy]).all():
        raise ValueError(
            f"calibration {what}: to_tcp_xyz {xyz.tolist()} and to_tcp_rpy_deg {rpy.tolist()} must be "
            "3 finite numbers each (m; degrees, extrinsic xyz)"
        )
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()
    T[:3, 3] = xyz
    return T


@dataclass(frozen=True)
class WristCameraSpec:
    """The wrist (SLAM) camera → TCP extrinsic: the TCP's pose in the frame of the poses ORB-SLAM3
    writes (OpenCV camera frame: x right, y down, z forward), translation (m) and rotation (deg, xyz).
    map-from-TCP = map-from-camera (SLAM) @ to_tcp()."""

    to_tcp_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    to_tcp_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        _extrinsic(self.to_tcp_xyz, self.to_tcp_rpy_deg, "wrist_camera")

    def to_tcp(self) -> np.ndarray:
        return _extrinsic(self.to_tcp_xyz, self.to_tcp_rpy_deg, "wrist_camera")


@dataclass(frozen=True)
class TriggerCalibration:
    open_reading: float  # raw IR reading with the trigger released (jaws fully open)
    closed_reading: float  # raw reading with the trigger fully pulled (jaws closed)

    def __post_init__(self):
        if not np.isfinite([self.open_reading, self.closed_reading]).all():
            raise ValueError(f"trigger readings must be finite, got {self}")
        if abs(self.open_reading - self.closed_reading) < 1e-9:
            raise ValueError(
                f"trigger calibration has open = closed = {self.open_reading}: the two states were not "
                "distinguished (sensor unplugged or the trigger not moved); record both again"
            )


@dataclass(frozen=True)
class GripperSpec:
    stroke: float = 0.085  # jaw opening range (m): 85 mm for the Robotiq 2F-85
    speed_limit: float = 0.1  # max jaw speed of the robot's gripper (m/s)
    finger_open: float | None = None  # finger joint position for command 1 (simulation)
    finger_closed: float | None = None  # ... for command 0

    def __post_init__(self):
        if self.stroke <= 0 or self.speed_limit <= 0:
            raise ValueError(f"gripper stroke and speed limit must be > 0, got {self}")


@dataclass(frozen=True)
class RigCalibration:
    name: str
    gripper: GripperSpec
    trigger: TriggerCalibration | None = None
    camera: CameraIntrinsics | None = None
    marker: MarkerSpec | None = None
    wrist_camera: WristCameraSpec | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def slam_to_tcp(self) -> np.ndarray:
        """camera-from-TCP (4x4) for the SLAM trajectory (vil.hardware.slam.fuse's `slam_to_tcp`)."""
        if self.wrist_camera is None:
            raise ValueError(
                f"rig {self.name!r} has no wrist_camera entry: SLAM tracks the wrist camera, and its "
                "trajectory needs the camera -> TCP extrinsic (wrist_camera: to_tcp_xyz [m], "
                "to_tcp_rpy_deg [deg]) before it can be fused with the ArUco track of the TCP"
            )
        return self.wrist_camera.to_tcp()

    # -- the paper's two-point map
    def width(self, reading) -> np.ndarray:
        """Jaw width (m) from raw trigger readings: linear through (open → stroke, closed → 0), clipped."""
        if self.trigger is None:
            raise ValueError(f"rig {self.name!r} has no trigger calibration; run python -m vil.calibrate")
        r = np.asarray(reading, float)
        o, c = self.trigger.open_reading, self.trigger.closed_reading
        return np.clip((r - c) / (o - c), 0.0, 1.0) * self.gripper.stroke

    def command(self, reading) -> np.ndarray:
        """Normalised gripper command in [0, 1] (1 = open) from raw readings."""
        return self.width(reading) / self.gripper.stroke

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {k: v for k, v in d.items() if v not in (None, {})}

    def save(self, path: str | Path) -> Path:
        import yaml

        from vil.core.io import atomic_write_text

        path = Path(path)
        body = yaml.safe_dump(_plain(self.to_dict()), sort_keys=False)
        atomic_write_text(path, f"# Rig calibration written by python -m vil.calibrate\n{body}")
        return path


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return float(x) if isinstance(x, np.floating) else x


KNOWN = {"name", "gripper", "trigger", "camera", "marker", "wrist_camera", "extra", "description"}


def load_calibration(cfg: Mapping[str, Any] | str | Path) -> RigCalibration:
    """From a config mapping (the `calibration` group), a YAML file, or a rig name in conf/calibration/."""
    if not isinstance(cfg, Mapping):
        from omegaconf import OmegaConf

        from vil.core.config import group_option, group_options

        p = Path(cfg)
        if not p.suffix:  # a rig name: an option of the `calibration` group
            if str(cfg) not in group_options("calibration"):
                raise ValueError(f"unknown rig {cfg!r}; valid rigs: {group_options('calibration')}")
            cfg = group_option("calibration", str(cfg))
        else:  # a file of the user's (e.g. one vil.calibrate wrote)
            cfg = OmegaConf.to_container(OmegaConf.load(p), resolve=True)
    cfg = dict(cfg)
    bad = set(cfg) - KNOWN
    if bad:
        raise ValueError(f"calibration has unknown keys {sorted(bad)}; valid keys: {sorted(KNOWN)}")
    _need(cfg, ("name", "gripper"), "rig")

    def build(cls, key, req):
        d = cfg.get(key)
        if d is None:
            return None
        d = dict(d)
        _need(d, req, key)
        fields = set(cls.__dataclass_fields__)
        unknown = set(d) - fields
        if unknown:
            raise ValueError(f"calibration {key}: unknown keys {sorted(unknown)}; valid: {sorted(fields)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    return RigCalibration(
        name=str(cfg["name"]),
        gripper=build(GripperSpec, "gripper", ()),
        trigger=build(TriggerCalibration, "trigger", ("open_reading", "closed_reading")),
        camera=build(CameraIntrinsics, "camera", ("width", "height", "fx", "fy", "cx", "cy")),
        marker=build(MarkerSpec, "marker", ("size",)),
        wrist_camera=build(WristCameraSpec, "wrist_camera", ("to_tcp_xyz", "to_tcp_rpy_deg")),
        extra=dict(cfg.get("extra") or {}),
    )
