"""ArUco tracking on rendered frames: detection rate, pose error, the TCP offset, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vil.hardware.calibration import load_calibration
from vil.hardware.tracking import detect_marker, render_marker, track

RIG = load_calibration("d435i_rig")
FACING = Rotation.from_euler("x", 180, degrees=True)  # marker z towards the camera


def _poses(rng, n, z=(0.4, 1.0), tilt=40):
    out = []
    for _ in range(n):
        T = np.eye(4)
        T[:3, :3] = (
            Rotation.from_euler("xyz", rng.uniform(-tilt, tilt, 3), degrees=True) * FACING
        ).as_matrix()
        T[:3, 3] = [rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15), rng.uniform(*z)]
        out.append(T)
    return out


def test_detection_rate_and_pose_error_on_rendered_frames():
    """4 cm marker, 615 px focal length, 0.4-1.0 m, ±40° tilt, blur 0.8 px, noise 3 grey levels.
    Expected depth noise of a square of side s seen at z: z² σ / (f s) ≈ 6 mm at 0.7 m for 0.3 px of
    corner noise, so a 15 mm median leaves room; rotations of such a small square are a few degrees."""
    rig = dataclasses.replace(RIG, marker=dataclasses.replace(RIG.marker, to_tcp_xyz=(0, 0, 0)))
    rng = np.random.default_rng(0)
    pos, ang, seen = [], [], 0
    for T in _poses(rng, 60):
        E = detect_marker(rig, render_marker(rig, T, rng=rng))
        if E is None:
            continue
        seen += 1
        pos.append(1e3 * np.linalg.norm(E[:3, 3] - T[:3, 3]))
        ang.append(np.degrees(Rotation.from_matrix(E[:3, :3].T @ T[:3, :3]).magnitude()))
    assert seen >= 0.95 * 60
    assert np.median(pos) < 15 and np.median(ang) < 3


def test_tcp_offset_is_applied_in_the_marker_frame():
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = FACING.as_matrix(), [0.0, 0.0, 0.5]
    E = detect_marker(RIG, render_marker(RIG, T, noise_std=0, blur_px=0))
    want = T @ RIG.marker.to_tcp()
    assert np.linalg.norm(E[:3, 3] - want[:3, 3]) < 0.01


def test_marker_seen_from_behind_or_never_seen():
    T = np.eye(4)
    T[:3, 3] = [0, 0, 0.5]  # facing away: the print is mirrored, not a valid marker
    assert detect_marker(RIG, render_marker(RIG, T)) is None
    with pytest.raises(ValueError, match="marker 7 \\(DICT_4X4_50\\) never detected in 3 frames"):
        track(RIG, np.arange(3) / 30, [np.full((480, 640), 128, np.uint8)] * 3)
    bad = dataclasses.replace(RIG, marker=dataclasses.replace(RIG.marker, dictionary="DICT_4X4"))
    with pytest.raises(ValueError, match="unknown ArUco dictionary 'DICT_4X4'"):
        detect_marker(bad, np.zeros((480, 640), np.uint8))
