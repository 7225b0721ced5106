"""Host side of the handheld gripper: calibration, trigger logs, clock sync, relative actions, speed limit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vil.hardware.actions import absolute_poses, limit_speed, pose_to_vec, relative_actions, vec_to_pose
from vil.hardware.calibration import load_calibration
from vil.hardware.sync import fit_clock, to_frames
from vil.hardware.trigger_log import parse_lines


def test_calibration_round_trip_and_two_point_map(tmp_path):
    rig = load_calibration("d435i_rig")
    again = load_calibration(rig.save(tmp_path / "rig.yaml"))
    assert again == rig
    o, c = rig.trigger.open_reading, rig.trigger.closed_reading
    assert rig.width(o) == pytest.approx(0.085) and rig.width(c) == pytest.approx(0.0)
    assert rig.command((o + c) / 2) == pytest.approx(0.5)
    assert rig.width(c + 2 * (c - o)) == 0.0 and rig.width(o - 50) == pytest.approx(0.085)  # clipped


def test_the_simulation_takes_its_gripper_from_the_sim_calibration():
    from vil.sim.constants import PUPPET_GRIPPER

    g = load_calibration("sim").gripper
    assert (PUPPET_GRIPPER.open, PUPPET_GRIPPER.closed) == (g.finger_open, g.finger_closed)


def test_bad_calibrations_are_refused():
    base = {"name": "x", "gripper": {"stroke": 0.085}}
    with pytest.raises(ValueError, match="open = closed = 300"):
        load_calibration({**base, "trigger": {"open_reading": 300, "closed_reading": 300}})
    with pytest.raises(ValueError, match="unknown keys \\['strok'\\]"):
        load_calibration({"name": "x", "gripper": {"strok": 0.085}})
    with pytest.raises(ValueError, match="missing \\['closed_reading'\\]"):
        load_calibration({**base, "trigger": {"open_reading": 1}})
    with pytest.raises(ValueError, match="unknown rig 'nope'"):
        load_calibration("nope")


def test_trigger_log_parsing_and_bad_logs():
    lines = [
        "# vil-trigger v1",
        "# mark open",
        "10.0,1000,210",
        "10.1,2000,212",
        "# mark closed",
        "10.2,3000,650",
    ]
    log = parse_lines(lines)
    assert log.raw.tolist() == [210, 212, 650] and log.marks == {"open": [0, 1], "closed": [2]}
    assert log.device_t.tolist() == [0.001, 0.002, 0.003] and log.host_t.tolist() == [10.0, 10.1, 10.2]
    with pytest.raises(ValueError, match=":2: 2 columns in '2000,212', earlier lines had 3"):
        parse_lines(["10.0,1000,210", "2000,212"])
    with pytest.raises(ValueError, match="device time goes backwards"):
        parse_lines(["1000,210", "900,212"])
    with pytest.raises(ValueError, match="not a number"):
        parse_lines(["1000,abc"])


def test_clock_drift_is_recovered_and_frames_are_synchronised():
    rng = np.random.default_rng(0)
    dev = np.arange(0, 60, 1 / 40)  # 40 Hz trigger for a minute
    host = 1000.0 + (1 + 80e-6) * dev + rng.exponential(0.004, len(dev))  # 80 ppm, USB delays
    fit = fit_clock(dev, host)
    assert abs(fit.drift_ppm - 80) < 10 and abs(fit.offset - 1000.0) < 2e-3
    width = 0.04 + 0.04 * np.sin(dev)  # a slowly moving jaw
    frames = 1000.0 + np.arange(0.5, 59.5, 1 / 30)
    est, ok = to_frames(fit.to_host(dev), width, frames)
    truth = 0.04 + 0.04 * np.sin((frames - 1000.0) / (1 + 80e-6))
    assert ok.all() and np.abs(est - truth).max() < 2e-4  # < 0.2 mm of jaw width
    gap = np.r_[dev[:800], dev[1000:]]  # 5 s of lost samples
    _, ok = to_frames(fit.to_host(gap), np.r_[width[:800], width[1000:]], frames)
    assert not ok.all() and ok.sum() > 0.85 * len(frames)


def test_relative_actions_round_trip_exactly():
    rng = np.random.default_rng(1)
    T = np.tile(np.eye(4), (11, 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(11, 3))).as_matrix()
    T[:, :3, 3] = rng.normal(size=(11, 3))
    rel = relative_actions(T[0], T[1:])
    assert np.abs(absolute_poses(T[0], rel) - T[1:]).max() < 1e-12
    assert np.abs(vec_to_pose(pose_to_vec(rel)) - rel).max() < 1e-12
    # invariant to the frame a demonstration was recorded in
    W = np.eye(4)
    W[:3, :3], W[:3, 3] = Rotation.from_euler("z", 90, degrees=True).as_matrix(), [1, 2, 3]
    assert np.abs(relative_actions(W @ T[0], W @ T[1:]) - rel).max() < 1e-12


@pytest.mark.parametrize("signal", ["square", "noise", "chirp", "steps"])
def test_speed_limit_holds_on_adversarial_trigger_signals(signal):
    rng = np.random.default_rng(2)
    dt, vmax, n = 0.02, 0.1, 500
    t = np.arange(n) * dt
    w = {
        "square": 0.085 * (np.sin(2 * np.pi * 7 * t) > 0),
        "noise": rng.uniform(0, 0.085, n),
        "chirp": 0.0425 + 0.0425 * np.sin(2 * np.pi * t * t * 5),
        "steps": 0.085 * (rng.random(n) > 0.5).cumsum() % 2,
    }[signal]
    out = limit_speed(w, current=0.085, speed_limit=vmax, dt=dt)
    assert np.abs(np.diff(np.r_[0.085, out])).max() <= vmax * dt + 1e-12


def test_speed_limit_moves_early_so_the_motion_completes():
    dt, vmax = 0.1, 0.1  # 10 Hz, 1 cm per step
    w = np.r_[np.full(20, 0.085), np.zeros(10)]  # close fully at step 20 of a 30-step chunk
    out = limit_speed(w, current=0.085, speed_limit=vmax, dt=dt)
    assert out[20] == pytest.approx(0.0, abs=1e-12)  # closed on time: it started 9 steps early
    assert out[10] == pytest.approx(0.085) and 0 < out[15] < 0.085
    naive = np.minimum.accumulate(np.maximum(w, 0.085 - vmax * dt * np.maximum(0, np.arange(30) - 19)))
    assert naive[20] > 0.07  # a plain rate limiter would still be open at that step
