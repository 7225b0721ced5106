"""SLAM + ArUco fusion on a synthetic demonstration with known ground truth."""

from __future__ import annotations

import numpy as np
import pytest
from evo.core.trajectory import PoseTrajectory3D
from scipy.spatial.transform import Rotation

from vil.hardware.calibration import load_calibration
from vil.hardware.slam import UsabilityRule, fuse, read_tum, write_tum
from vil.hardware.tracking import MarkerTrack


def _demo(rng, n=300, fps=30, pitch_deg=0.0):
    t = np.arange(n) / fps
    T = np.tile(np.eye(4), (n, 1, 1))  # map-from-TCP ground truth: a reach, a dip to the table, a lift
    T[:, :3, 3] = np.c_[0.3 * np.sin(t / 3), 0.1 * t / t[-1], 0.25 - 0.2 * np.exp(-((t - 5) ** 2))]
    T[:, :3, :3] = Rotation.from_euler(
        "zy", np.c_[20 * np.sin(t), pitch_deg * np.sin(0.7 * t)], degrees=True
    ).as_matrix()  # yaw about the approach axis and, with pitch_deg, a tilt of it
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
    f = fuse(slam, aruco, slam_to_tcp=np.eye(4))  # this SLAM track is the TCP's already
    assert np.abs(f.map_T_cam[:3, 3] - map_T_cam[:3, 3]).max() < 0.005
    assert f.gap_s_slam_only > 0.5 and not f.usable_slam_only
    assert f.usable and f.gap_s < 0.5 and f.rmse_mm < 10, f.reason
    filled = f.source == 2
    err = 1e3 * np.linalg.norm(f.poses[filled, :3, 3] - gt[filled, :3, 3], axis=1)
    assert filled.sum() > 10 and np.median(err) < 10


def _rot_err_deg(A, B):
    return np.degrees(Rotation.from_matrix(np.swapaxes(A[:, :3, :3], 1, 2) @ B[:, :3, :3]).magnitude())


def test_a_wrist_camera_track_needs_the_camera_to_tcp_extrinsic():
    """ORB-SLAM3 tracks the wrist camera (the rig's calibrated mount: 16 cm from the TCP, pitched
    20 deg); ArUco tracks the TCP. The same demonstration, fused with and without the extrinsic. The
    lever arm lies almost along the approach axis, so only tilts of that axis reveal it (a yaw-only
    motion leaves the two tracks rigidly related): the demonstration tilts by +-25 deg."""
    rng = np.random.default_rng(2)
    t, gt, map_T_cam, cam = _demo(rng, pitch_deg=25.0)
    cam_T_tcp = load_calibration("d435i_rig").slam_to_tcp()
    assert np.linalg.norm(cam_T_tcp[:3, 3]) > 0.15
    lost = gt[:, 2, 3] < 0.12
    wrist = gt @ np.linalg.inv(cam_T_tcp)  # map-from-camera: what the TUM file holds
    wrist[:, :3, 3] += rng.normal(0, 0.002, (len(t), 3))  # SLAM noise
    slam = PoseTrajectory3D(poses_se3=list(wrist[~lost]), timestamps=t[~lost])
    valid = rng.random(len(t)) > 0.2
    aruco = MarkerTrack(t, np.where(valid[:, None, None], cam, np.nan), valid)

    f = fuse(slam, aruco, slam_to_tcp=cam_T_tcp)
    have = f.source > 0
    pos = 1e3 * np.linalg.norm(f.poses[have, :3, 3] - gt[have, :3, 3], axis=1)
    # residual at the noise floor (4 mm ArUco + 2 mm SLAM, RMS of the 3-D difference ~ 7.7 mm)
    assert f.rmse_mm < 10 and f.usable, f.reason
    assert np.median(pos) < 5 and _rot_err_deg(f.poses[have], gt[have]).max() < 1.5

    g = fuse(slam, aruco, slam_to_tcp=np.eye(4))  # the camera's track taken for the TCP's
    # the 16 cm lever arm swings with the +-25 deg tilt (measured 48.8 mm against 8.0 mm; 48.2-48.9
    # over seeds 2-5): far over the 15 mm trust bar, ArUco is refused, and SLAM's gap near the table
    # makes the demonstration unusable ...
    assert g.rmse_mm > 2.5 * UsabilityRule().max_rmse_mm and not g.usable, g.reason
    assert "ArUco not used: alignment residual" in g.reason
    # ... and what SLAM gives is the camera, 16 cm and 20 deg away from the TCP
    have = g.source > 0
    pos = 1e3 * np.linalg.norm(g.poses[have, :3, 3] - gt[have, :3, 3], axis=1)
    assert np.median(pos) > 150 and np.median(_rot_err_deg(g.poses[have], gt[have])) > 19


def test_the_extrinsic_must_be_rigid():
    rng = np.random.default_rng(3)
    t, gt, _, cam = _demo(rng, n=60)
    slam = PoseTrajectory3D(poses_se3=list(gt), timestamps=t)
    track = MarkerTrack(t, cam, np.ones(len(t), bool))
    with pytest.raises(
        ValueError, match=r"slam_to_tcp \(camera-from-TCP\) is not a rigid transform.*det R = -1.000"
    ):
        fuse(slam, track, slam_to_tcp=np.diag([1.0, 1, -1, 1]))
    with pytest.raises(ValueError, match=r"must be a finite 4x4 rigid transform, got shape \(3, 3\)"):
        fuse(slam, track, slam_to_tcp=np.eye(3))
    with pytest.raises(ValueError, match="has no wrist_camera entry"):
        load_calibration("sim").slam_to_tcp()
    with pytest.raises(ValueError, match=r"wrist_camera: to_tcp_xyz \[0.0, 0.1\] and to_tcp_rpy_deg"):
        load_calibration(
            {
                "name": "x",
                "gripper": {},
                "wrist_camera": {"to_tcp_xyz": [0, 0.1], "to_tcp_rpy_deg": [0, 0, 0]},
            }
        )


def test_verdicts_name_their_reason():
    rng = np.random.default_rng(1)
    t, gt, _, cam = _demo(rng)
    slam = PoseTrajectory3D(poses_se3=list(gt[t < 4]), timestamps=t[t < 4])  # lost for the last 6 s
    never = MarkerTrack(t, np.full_like(cam, np.nan), np.zeros(len(t), bool))
    f = fuse(slam, never, slam_to_tcp=np.eye(4))
    assert not f.usable and "only 0 samples seen by both" in f.reason
    wrong = cam.copy()
    wrong[:, :3, 3] += rng.normal(0, 0.05, (len(t), 3))  # a marker offset calibrated wrong / outliers
    f = fuse(
        slam,
        MarkerTrack(t, wrong, np.ones(len(t), bool)),
        UsabilityRule(max_rmse_mm=15),
        slam_to_tcp=np.eye(4),
    )
    assert not f.usable and "ArUco not used: alignment residual" in f.reason and "SLAM gap" in f.reason
    assert not (f.source == 2).any()  # untrusted ArUco fills nothing


def test_tum_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_tum(tmp_path / "none.txt")
    (tmp_path / "back.txt").write_text("1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match="not strictly increasing"):
        read_tum(tmp_path / "back.txt")
