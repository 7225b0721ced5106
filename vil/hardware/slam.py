"""SLAM trajectories (ORB-SLAM3's TUM output) fused with the exocentric ArUco track.
ORB-SLAM3's poses are the wrist camera's, in its own map frame, absent where tracking was lost; the
ArUco track is the tool centre point's (TCP). `fuse` moves the SLAM poses to the TCP with the rig's
`wrist_camera` extrinsic (`RigCalibration.slam_to_tcp()`), estimates the rigid map ← camera transform on
the shared samples (Umeyama, no scale: both are metric), fills SLAM's gaps with transformed ArUco poses
only when the overlap's residual is at most `max_rmse_mm` over at least `min_overlap` samples (else it
judges SLAM alone), and gives a verdict by a fixed `UsabilityRule`: usable iff the longest stretch
without a pose is at most `max_gap_s`. Trajectory I/O, association and alignment are evo's. The
pipeline: docs/hardware.md."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from evo.core import geometry
from evo.core.trajectory import PoseTrajectory3D
from evo.tools import file_interface

from vil.hardware.tracking import MarkerTrack

__all__ = ["read_tum", "write_tum", "UsabilityRule", "Fused", "fuse", "longest_gap", "check_rigid"]


def read_tum(path: str | Path) -> PoseTrajectory3D:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"SLAM trajectory {p} does not exist")
    traj = file_interface.read_tum_trajectory_file(str(p))
    if np.any(np.diff(traj.timestamps) <= 0):
        raise ValueError(f"{p}: timestamps are not strictly increasing")
    return traj


def write_tum(path: str | Path, traj: PoseTrajectory3D) -> None:
    file_interface.write_tum_trajectory_file(str(path), traj)


def longest_gap(have: np.ndarray, t: np.ndarray) -> float:
    """Longest time span (s) between frames that have a pose (the ends count as gaps too)."""
    idx = np.nonzero(have)[0]
    if len(idx) == 0:
        return float(t[-1] - t[0])
    edges = np.r_[t[0], t[idx], t[-1]]
    return float(np.diff(edges).max())


@dataclass(frozen=True)
class UsabilityRule:
    max_gap_s: float = 0.5  # the policy's query period in the real-world setting (0.5 s)
    max_rmse_mm: float = 15.0  # ArUco depth noise at ~1 m for a 4 cm marker is ~10 mm
    min_overlap: int = 30  # samples both trackers have (1 s at 30 Hz)


@dataclass
class Fused:
    t: np.ndarray  # frame times
    poses: np.ndarray  # (N, 4, 4) map-from-TCP, NaN where neither tracker has a pose
    source: np.ndarray  # (N,) 0 none, 1 SLAM, 2 ArUco
    map_T_cam: np.ndarray | None
    overlap: int
    rmse_mm: float | None
    gap_s: float
    gap_s_slam_only: float
    usable: bool
    usable_slam_only: bool
    reason: str
    info: dict = field(default_factory=dict)


def _nearest(src_t: np.ndarray, t: np.ndarray, max_dt: float) -> tuple[np.ndarray, np.ndarray]:
    k = np.clip(np.searchsorted(src_t, t), 1, len(src_t) - 1)
    k = np.where(np.abs(src_t[k - 1] - t) < np.abs(src_t[k] - t), k - 1, k)
    return k, np.abs(src_t[k] - t) <= max_dt


def check_rigid(T, what: str) -> np.ndarray:
    """T as a (4, 4) float rigid transform (rotation orthonormal with det +1, last row 0 0 0 1)."""
    T = np.asarray(T, float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"{what} must be a finite 4x4 rigid transform, got shape {T.shape}: {T.tolist()}")
    R = T[:3, :3]
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > 1e-6 or np.linalg.det(R) < 0 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError(
            f"{what} is not a rigid transform (|R^T R - I| = {err:.2g}, det R = {np.linalg.det(R):.3f}, "
            f"last row {T[3].tolist()}); valid: a rotation (orthonormal, det +1) and last row [0, 0, 0, 1]"
        )
    return T


def fuse(
    slam: PoseTrajectory3D,
    aruco: MarkerTrack,
    rule: UsabilityRule = UsabilityRule(),
    max_dt: float = 1 / 60,
    *,
    slam_to_tcp: np.ndarray,
) -> Fused:
    """Fused map-from-TCP poses at the ArUco track's frame times, and the demo's verdict.

    slam: ORB-SLAM3's map-from-camera trajectory. slam_to_tcp: camera-from-TCP (4x4), the rig's
    `RigCalibration.slam_to_tcp()`; required, so that no caller fuses a camera track with a TCP track
    by omission (np.eye(4) states that the SLAM poses already are the TCP's)."""
    cam_T_tcp = check_rigid(slam_to_tcp, "slam_to_tcp (camera-from-TCP)")
    t = aruco.t
    k, have_slam = _nearest(np.asarray(slam.timestamps), t, max_dt)
    slam_T = np.asarray(slam.poses_se3)[k] @ cam_T_tcp  # map-from-camera → map-from-TCP
    both = have_slam & aruco.valid
    gap_slam = longest_gap(have_slam, t)
    out = np.full((len(t), 4, 4), np.nan)
    src = np.zeros(len(t), int)
    out[have_slam], src[have_slam] = slam_T[have_slam], 1
    map_T_cam, rmse = None, None
    if both.sum() >= rule.min_overlap:
        x = aruco.poses[both, :3, 3].T  # camera frame
        y = slam_T[both, :3, 3].T  # map frame
        R, tr, _ = geometry.umeyama_alignment(x, y, with_scale=False)
        map_T_cam = np.eye(4)
        map_T_cam[:3, :3], map_T_cam[:3, 3] = R, tr
        rmse = float(1e3 * np.sqrt(np.mean(np.sum((R @ x + tr[:, None] - y) ** 2, 0))))
    trusted = map_T_cam is not None and rmse <= rule.max_rmse_mm
    if trusted:  # ArUco fills SLAM's gaps only when the two agree on their overlap
        fill = aruco.valid & ~have_slam
        out[fill], src[fill] = map_T_cam[None] @ aruco.poses[fill], 2
    gap = longest_gap(src > 0, t)
    usable_slam_only = gap_slam <= rule.max_gap_s
    slam_says = (
        "SLAM alone is complete enough"
        if usable_slam_only
        else f"SLAM gap {gap_slam:.2f} s > {rule.max_gap_s} s"
    )
    if map_T_cam is None:
        usable = usable_slam_only
        reason = f"only {int(both.sum())} samples seen by both trackers (< {rule.min_overlap}): no fusion; {slam_says}"
    elif not trusted:
        usable = usable_slam_only  # fusion never makes a demonstration worse than SLAM alone
        reason = f"ArUco not used: alignment residual {rmse:.1f} mm > {rule.max_rmse_mm} mm; {slam_says}"
    elif gap > rule.max_gap_s:
        usable, reason = False, f"longest gap {gap:.2f} s > {rule.max_gap_s} s even after filling"
    else:
        usable, reason = True, f"longest gap {gap:.2f} s, residual {rmse:.1f} mm"
    return Fused(
        t, out, src, map_T_cam, int(both.sum()), rmse, gap, gap_slam, usable, usable_slam_only, reason,
        {"slam_to_tcp": cam_T_tcp},
    )  # fmt: skip
