"""Recording sessions on the rig, and a session → one demonstration.
`record_session` reads every camera (anything with `read() -> (host_time, image)`: `RealSenseCamera` on
the rig) and the trigger's serial stream (a thread host-stamps each line) for `duration` seconds and
saves `session.npz` + `trigger.log`, atomically. `session_to_demo` turns a saved session plus
ORB-SLAM3's TUM trajectory of it into a `Demo`: the exocentric camera's ArUco track, the SLAM + ArUco
fusion and its verdict (SLAM's wrist-camera poses moved to the TCP first), and the trigger's clock
fitted to the host's with its jaw width interpolated to the frames. The pipeline: docs/hardware.md."""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Protocol

import numpy as np

from vil.core.io import atomic_savez, atomic_write_text
from vil.hardware.calibration import RigCalibration
from vil.hardware.recorder import Demo
from vil.hardware.slam import UsabilityRule, fuse, read_tum
from vil.hardware.sync import fit_clock, to_frames
from vil.hardware.tracking import track
from vil.hardware.trigger_log import read_log

__all__ = ["Camera", "record_session", "session_to_demo"]


class Camera(Protocol):
    def read(self) -> tuple[float, np.ndarray]: ...


def _trigger_reader(port: str, baud: int, lines: list[str], stop: threading.Event) -> None:
    import serial

    with serial.serial_for_url(port, baudrate=baud, timeout=0.1) as ser:
        ser.reset_input_buffer()
        ser.readline()  # drop a line cut by the flush
        while not stop.is_set():
            raw = ser.readline().decode("ascii", errors="replace").strip()
            if raw and not raw.startswith("#"):
                lines.append(f"{time.time():.6f},{raw}")


def record_session(
    cameras: Mapping[str, Camera], trigger_port: str, duration: float, out_dir: str | Path, baud: int = 115200
) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines: list[str] = []
    stop = threading.Event()
    th = threading.Thread(target=_trigger_reader, args=(trigger_port, baud, lines, stop), daemon=True)
    th.start()
    frames: dict[str, list[np.ndarray]] = {c: [] for c in cameras}
    stamps: dict[str, list[float]] = {c: [] for c in cameras}
    wait_end = time.time() + 2.0
    while len(lines) < 2 and time.time() < wait_end:  # frames only once the trigger is streaming
        time.sleep(0.005)
    t_end = time.time() + duration
    try:
        while len(lines) >= 2 and time.time() < t_end:
            for name, cam in cameras.items():
                t, img = cam.read()
                frames[name].append(img)
                stamps[name].append(t)
        time.sleep(0.1)  # a few trigger samples beyond the last frame, so every frame is bracketed
    finally:
        stop.set()
        th.join()
    if len(lines) < 10:
        raise RuntimeError(
            f"trigger port {trigger_port}: only {len(lines)} samples in {duration} s (is the firmware running?)"
        )
    atomic_write_text(out / "trigger.log", "\n".join(lines) + "\n")
    arrays = {f"images_{c}": np.stack(v) for c, v in frames.items()}
    arrays.update({f"t_{c}": np.asarray(v) for c, v in stamps.items()})
    atomic_savez(out / "session.npz", **arrays)
    return out


def session_to_demo(
    session_dir: str | Path,
    slam_tum: str | Path,
    rig: RigCalibration,
    exo: str = "exo",
    wrist: str = "wrist",
    rule: UsabilityRule | None = None,
    max_trigger_gap: float = 0.1,
) -> Demo:
    rule = rule or UsabilityRule()
    slam_to_tcp = rig.slam_to_tcp()  # before any file is read: a rig without it fails at once
    d = Path(session_dir)
    z = np.load(d / "session.npz")
    t = z[f"t_{exo}"]
    aruco = track(rig, t, z[f"images_{exo}"])
    fused = fuse(read_tum(slam_tum), aruco, rule, slam_to_tcp=slam_to_tcp)
    log = read_log(d / "trigger.log")
    clock = fit_clock(log.device_t, log.host_t)
    width, ok = to_frames(clock.to_host(log.device_t), rig.command(log.raw), t, max_gap=max_trigger_gap)
    usable, reason = fused.usable, fused.reason
    if not ok.all():
        usable, reason = False, f"trigger samples missing for {int((~ok).sum())} frames; {reason}"
    tw = z[f"t_{wrist}"]
    k = np.clip(np.searchsorted(tw, t), 0, len(tw) - 1)  # wrist frame nearest after each exo frame
    images = {wrist: z[f"images_{wrist}"][k], exo: _rgb(z[f"images_{exo}"])}
    poses = _fill_short_gaps(t, fused.poses) if usable else fused.poses
    return Demo(t, images, poses, width, usable, f"{reason}; clock drift {clock.drift_ppm:.0f} ppm")


def _fill_short_gaps(t: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Frames without a pose inside a usable demonstration (gaps within the rule's limit): positions
    linearly, rotations by slerp between the neighbouring poses; ends held."""
    from scipy.spatial.transform import Rotation, Slerp

    have = ~np.isnan(poses[:, 0, 0])
    if have.all():
        return poses
    out = poses.copy()
    tv = t[have]
    tq = np.clip(t, tv[0], tv[-1])
    for j in range(3):
        out[:, j, 3] = np.interp(tq, tv, poses[have, j, 3])
    out[:, :3, :3] = Slerp(tv, Rotation.from_matrix(poses[have, :3, :3]))(tq).as_matrix()
    out[:, 3] = [0, 0, 0, 1]
    out[have] = poses[have]
    return out


def _rgb(x: np.ndarray) -> np.ndarray:
    return np.repeat(x[..., None], 3, -1) if x.ndim == 3 else x
