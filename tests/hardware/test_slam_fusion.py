"""SLAM + ArUco fusion on a synthetic demonstration with known ground truth."""

from __future__ import annotations

import numpy as np
import pytest
from evo.core.trajectory import PoseTrajectory3D
from scipy.spatial.transform import Rotation

from vil.hardware.slam import UsabilityRule, fuse, read_tum, write_tum
from vil.hardware.tracking import MarkerTrack


def _demo(rng, n=300, fps=30):
    t = np.arange(n) / fps
    T = np.tile(np.eye(4), (n, 1, 1))  # map-from-TCP ground truth: a reach, a dip to the table, a lift
    T[:, :3, 3] = np.c_[0.3 * np.sin(t / 3), 0.1 * t / t[-1], 0.25 - 0.2 * np.exp(-((t - 5) ** 2))]
    T[:, :3, :3] = Rotation.from_euler("z", 20 * np.sin(t)[:, None], degrees=True).as_matrix()
    map_T_cam = np.eye(4)
    map_T_cam[:3, :3] = Rotation.from_euler("xyz", [120, 5, -30], degrees=True).as_matrix()
    map_T_cam[:3, 3] = [0.2, -0.8, 0.6]
    cam = np.linalg.inv(map_T_cam)[None] @ T
    cam[:, :3, 3] += rng.normal(0, 0.004, (n, 3))  # ArUco noise
    return t, T, map_T_cam, cam


def test_fusion_fills_slam_dropouts_and_recovers_the_transform(tmp_path):
    rng = np.random.default_rng(0)
    t, gt, map_T_cam, cam = _demo(rng)
    lost = gt[:, 2, 3] < 0.12  # tracking lost close to the table surface
    assert 0.05 < lost.mean() < 0.5
    slam = PoseTrajectory3D(poses_se3=list(gt[~lost]), timestamps=t[~lost])
    write_tum(tmp_path / "slam.txt", slam)  # the gap survives the TUM round trip
    slam = read_tum(tmp_path / "slam.txt")
    valid = rng.random(len(t)) > 0.2  # marker occluded 20 % of the time
    aruco = MarkerTrack(t, np.where(valid[:, None, None], cam, np.nan), valid)
    f = fuse(slam, aruco)
    assert np.abs(f.map_T_cam[:3, 3] - map_T_cam[:3, 3]).max() < 0.005
    assert f.gap_s_slam_only > 0.5 and not f.usable_slam_only
    assert f.usable and f.gap_s < 0.5 and f.rmse_mm < 10, f.reason
    filled = f.source == 2
    err = 1e3 * np.linalg.norm(f.poses[filled, :3, 3] - gt[filled, :3, 3], axis=1)
    assert filled.sum() > 10 and np.median(err) < 10


def test_verdicts_name_their_reason():
    rng = np.random.default_rng(1)
    t, gt, _, cam = _demo(rng)
    slam = PoseTrajectory3D(poses_se3=list(gt[t < 4]), timestamps=t[t < 4])  # lost for the last 6 s
    never = MarkerTrack(t, np.full_like(cam, np.nan), np.zeros(len(t), bool))
    f = fuse(slam, never)
    assert not f.usable and "only 0 samples seen by both" in f.reason
    wrong = cam.copy()
    wrong[:, :3, 3] += rng.normal(0, 0.05, (len(t), 3))  # a marker offset calibrated wrong / outliers
    f = fuse(slam, MarkerTrack(t, wrong, np.ones(len(t), bool)), UsabilityRule(max_rmse_mm=15))
    assert not f.usable and "ArUco not used: alignment residual" in f.reason and "SLAM gap" in f.reason
    assert not (f.source == 2).any()  # untrusted ArUco fills nothing


def test_tum_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_tum(tmp_path / "none.txt")
    (tmp_path / "back.txt").write_text("1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match="not strictly increasing"):
        read_tum(tmp_path / "back.txt")
