"""Handheld demonstrations → episodes in the same HDF5 format as the scripted data.
A demonstration is one recording's synchronised streams (frame times, `wrist` and `exo` images, the
fused tool-centre trajectory in the map frame, the trigger's gripper command at the frames); its episode
holds absolute poses and gripper commands (`/observations/qpos[t]` = [pose(T_t), gripper_t],
`/action[t]` = the next frame's) and declares `frame: relative_to_current`, so training serves relative
chunks and only the gripper as proprioception, with no code of its own. The manifest and dataset.json
record `fps`, the deployment loop's action period; demonstrations whose rates differ by more than
`FPS_TOLERANCE` are refused. Sources: `RealSenseCamera` (extra `realsense`) and the trigger's serial
stream, on the host clock. Layout: docs/hardware.md."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vil.core.io import atomic_write_json
from vil.data.episode import write_episode
from vil.hardware.actions import pose_to_vec

__all__ = [
    "HANDHELD_SPEC",
    "Demo",
    "write_handheld_dataset",
    "RealSenseCamera",
    "frame_rate",
    "FPS_TOLERANCE",
]

FPS_TOLERANCE = 0.05  # relative spread of the demonstrations' frame rates accepted in one dataset

HANDHELD_SPEC = {
    "kind": "ee_pose_rot6d_gripper",
    "dim": 10,
    "names": ["x", "y", "z", "r11", "r21", "r31", "r12", "r22", "r32", "gripper"],
    "pose_slice": [0, 9],
    "gripper_indices": [9],
    "gripper": "normalised, 0 = closed, 1 = open",
    "frame": "relative_to_current",
    "serve_state": [9],
}


@dataclass
class Demo:
    t: np.ndarray  # (T,) host frame times (s)
    images: Mapping[str, np.ndarray]  # camera -> (T, H, W, 3) uint8
    tcp: np.ndarray  # (T, 4, 4) map-from-TCP
    gripper: np.ndarray  # (T,) normalised command in [0, 1]
    usable: bool = True
    reason: str = ""


def _episode_arrays(d: Demo) -> tuple[np.ndarray, np.ndarray]:
    if np.isnan(d.tcp).any():
        raise ValueError(
            "demonstration has frames without a pose: fuse SLAM and ArUco first (vil.hardware.slam)"
        )
    if not (len(d.t) == len(d.tcp) == len(d.gripper)):
        raise ValueError(f"stream lengths differ: t {len(d.t)}, tcp {len(d.tcp)}, gripper {len(d.gripper)}")
    if np.any(np.diff(d.t) <= 0):
        raise ValueError("frame times must increase strictly")
    state = np.c_[pose_to_vec(d.tcp), np.clip(d.gripper, 0, 1)]
    action = np.r_[state[1:], state[-1:]]  # the next pose; the last frame holds still
    return state, action


def frame_rate(t: np.ndarray) -> float:
    """Frames per second of one stream of host times: 1 / the median interval (robust to a late frame)."""
    t = np.asarray(t, float)
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ValueError(f"a frame rate needs >= 2 strictly increasing frame times, got {len(t)} frames")
    return float(1.0 / np.median(np.diff(t)))


def write_handheld_dataset(
    root: str | Path, demos: Sequence[Demo], name: str = "handheld", rig: str = "?"
) -> dict[str, Any]:
    """Usable demonstrations → episode_<i>.hdf5 + manifest.json + dataset.json (atomic writes)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    good = [d for d in demos if d.usable]
    if not good:
        raise ValueError(f"no usable demonstration among {len(demos)}: {[d.reason for d in demos][:3]}")
    rates = [frame_rate(d.t) for d in good]  # checked before anything is written
    fps = float(np.median(rates))
    off = [(i, round(r, 2)) for i, r in enumerate(rates) if abs(r / fps - 1) > FPS_TOLERANCE]
    if off:
        raise ValueError(
            f"demonstrations recorded at different frame rates: usable demos (index, fps) {off[:5]} differ "
            f"from the median {fps:.2f} fps by more than {FPS_TOLERANCE:.0%}; one dataset must share one "
            "rate (the deployment loop executes its actions at 1/fps), so record them at the same rate"
        )
    episodes, skipped = [], []
    for d in demos:
        if not d.usable:
            skipped.append(d.reason)
            continue
        i = len(episodes)
        state, action = _episode_arrays(d)
        f = root / f"episode_{i}.hdf5"
        write_episode(
            f, qpos=state, qvel=np.zeros_like(state), action=action, images=dict(d.images),
            attrs={"sim": False, "task": name, "seed": i, "success": True, "max_reward": 0, "rig": rig,
                   "cameras": list(d.images), "spec": {"action": HANDHELD_SPEC, "qpos": HANDHELD_SPEC},
                   "frame_times": d.t, "complete": True},
        )  # fmt: skip
        episodes.append(
            {"index": i, "seed": i, "success": True, "max_reward": 0, "file": f.name, "frames": len(d.t),
             "fps": rates[i]}
        )  # fmt: skip
    manifest = {"task": name, "num_episodes": len(episodes), "source": "handheld", "rig": rig, "fps": fps,
                "action_spec": HANDHELD_SPEC, "episodes": episodes, "skipped": skipped}  # fmt: skip
    for fname, obj in (
        ("manifest.json", manifest),
        ("dataset.json", {"source": "handheld", "name": name, "rig": rig, "fps": fps}),
    ):
        atomic_write_json(root / fname, obj, indent=1)
    return manifest


class RealSenseCamera:  # pragma: no cover - needs the device
    """Colour frames with host timestamps from an Intel RealSense (pyrealsense2)."""

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30):
        try:
            import pyrealsense2 as rs
        except ImportError as e:
            raise ImportError("RealSense capture needs pyrealsense2: pip install -e '.[realsense]'") from e
        import time

        self._time = time.time
        self.pipe, cfg = rs.pipeline(), rs.config()
        if serial:
            cfg.enable_device(serial)
        cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        self.pipe.start(cfg)

    def read(self) -> tuple[float, np.ndarray]:
        frames = self.pipe.wait_for_frames()
        return self._time(), np.asanyarray(frames.get_color_frame().get_data()).copy()

    def close(self) -> None:
        self.pipe.stop()
