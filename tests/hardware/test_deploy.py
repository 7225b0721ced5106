"""The real-world control loop on the MuJoCo robot: timing from the data's frame rate, relative →
absolute poses, gripper limit, and the refused timing combinations."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vil.hardware.actions import pose_to_vec, vec_to_pose
from vil.hardware.deploy import LoopConfig, MujocoRobot, dataset_fps, run_loop
from vil.hardware.recorder import Demo, write_handheld_dataset


def _step_policy(dx=0.002, close_at=1.0):
    """Every chunk: move +x by dx per action in the current EE frame; close the gripper after close_at s."""

    def fn(obs):
        rel = np.tile(pose_to_vec(np.eye(4)), (30, 1))
        rel[:, 0] = dx * (1 + np.arange(30))
        g = 0.0 if obs.t >= close_at else 1.0
        return np.c_[rel, np.full(30, g)]

    return fn


def _demos(fps, n=2, frames=40):
    t = np.arange(frames) / fps
    T = np.tile(np.eye(4), (frames, 1, 1))
    T[:, 0, 3] = 0.06 * t  # 6 cm/s
    return [Demo(t + 10.0 * k, {"wrist": np.zeros((frames, 8, 8, 3), np.uint8)}, T, np.ones(frames)) for k in range(n)]  # fmt: skip


def test_loop_executes_at_the_demonstrations_frame_rate(tmp_path):
    # the rate is read from the handheld dataset the policy would be trained on: 30 Hz recordings
    write_handheld_dataset(tmp_path / "ds", _demos(30.0))
    fps = dataset_fps(tmp_path / "ds")
    assert fps == pytest.approx(30.0)
    cfg = LoopConfig(fps=fps, duration=2.0)
    assert cfg.execute == 15 and cfg.action_dt == pytest.approx(1 / 30)  # 15 x 33 ms fill the 0.5 s
    robot = MujocoRobot(height=48, width=64)
    try:
        x0 = robot.observe().ee_pose.copy()
        log = run_loop(robot, _step_policy(), cfg)
        assert [round(q["t"], 3) for q in log.queries] == [0.0, 0.5, 1.0, 1.5]
        assert len(log.commands) == 4 * 15 and log.skipped == 0  # simulated time waits for the policy
        due = np.array([c[0] for c in log.commands])
        # every action at its timestamp: 1/fps apart across chunks (no 25 ms period, no pause at a query)
        assert np.allclose(np.diff(due), 1 / 30, atol=1e-9)
        for k, q in enumerate(log.queries):
            assert np.allclose(due[15 * k : 15 * k + 15], q["t"] + np.arange(1, 16) / 30, atol=1e-9)
        # the robot really sent each command at its due time, to within one of its control steps
        late = np.array(log.sent_at) - due
        assert late.min() >= -1e-9 and late.max() < robot.dt + 1e-9
        # the commanded motion has the demonstrated speed: dx per frame = 0.002 x 30 = 6 cm/s
        for k, q in enumerate(log.queries):
            for i in range(15):
                want = q["pose"] @ vec_to_pose(q["chunk"][i, :9])
                assert np.abs(log.commands[15 * k + i][1] - want).max() < 1e-12
                rel = np.linalg.inv(q["pose"]) @ log.commands[15 * k + i][1]
                assert rel[0, 3] == pytest.approx(0.06 * (due[15 * k + i] - q["t"]), abs=1e-12)
        # ... and the arm follows: +x along its own axis. The soft mocap weld lags and sags under
        # gravity, and since every chunk restarts from where the arm really is, lag and sag add up
        # (measured: 6.3 of the 12 cm commanded, 3.6 cm of sag): the test double is compliant, a position-controlled
        # arm is not.
        moved = np.linalg.inv(x0) @ robot.observe().ee_pose
        assert 0.04 < moved[0, 3] <= 0.12 + 1e-3 and abs(moved[1, 3]) < 0.005
        widths = np.array([c[2] for c in log.commands])
        stroke, vmax = robot.rig.gripper.stroke, robot.rig.gripper.speed_limit
        assert np.abs(np.diff(widths)).max() <= vmax / 30 + 1e-9  # the 2F-85 limit holds per 1/30 s
        assert widths[-1] < 0.2 * stroke  # and the close completes within the second
        # each query's latency is the measured policy time: positive, and under 5 s for this tiny
        # policy even on a busy machine (an unmeasured or stalled query fails)
        lat = np.array([q["latency_s"] for q in log.queries])
        assert (lat > 0).all() and lat.max() < 5.0, lat
    finally:
        robot.close()


def test_simulated_data_at_50_hz_executes_25_actions_per_query():
    robot = MujocoRobot(height=24, width=32)
    try:
        log = run_loop(robot, _step_policy(), LoopConfig(fps=50.0, duration=1.0))
        due = np.array([c[0] for c in log.commands])
        assert len(due) == 2 * 25 and np.allclose(np.diff(due), 0.02, atol=1e-9)
        assert np.allclose(np.array(log.sent_at), due, atol=1e-9)  # the sim's own 50 Hz grid
    finally:
        robot.close()


def test_the_frame_rate_is_found_for_older_datasets_and_mixed_rates_are_refused(tmp_path):
    root = tmp_path / "old"
    write_handheld_dataset(root, _demos(30.0))
    m = json.loads((root / "manifest.json").read_text())
    del m["fps"]  # written before the manifest kept the rate: the episodes' frame times give it
    (root / "manifest.json").write_text(json.dumps(m))
    assert dataset_fps(root) == pytest.approx(30.0)
    with pytest.raises(
        ValueError, match=r"different frame rates: usable demos \(index, fps\) \[\(2, 15.0\)\]"
    ):
        write_handheld_dataset(tmp_path / "mixed", [*_demos(30.0, 2), *_demos(15.0, 1)])
    assert not (tmp_path / "mixed" / "episode_0.hdf5").exists()  # refused before anything is written
    with pytest.raises(FileNotFoundError, match="pass the rate the demonstrations were recorded at"):
        dataset_fps(tmp_path / "none")


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"fps": 30.0, "execute": 20}, r"execute 20 actions at 30 fps take 0.6667 s, but the query period is 0.5 s.*valid: execute = 15, or query_period = 0.6667 s"),
        ({"fps": 30.0, "query_period": 0.45}, r"query_period 0.45 s is not a whole number of action periods at 30 fps.*0.4333 s \(13 actions\) or 0.4667 s \(14\)"),
        ({"fps": 30.0, "query_period": 1.5}, r"holds 45 actions at 30 fps but a chunk has only 30; valid: query_period <= 1.0000 s"),
        ({"fps": 30.0, "execute": 40}, r"execute \(40\) must not exceed the chunk \(30\); valid: 1..30"),
        ({"fps": 0.0}, r"LoopConfig.fps = 0.0; valid: > 0 Hz"),
        ({"fps": float("nan")}, r"LoopConfig.fps = nan; valid: > 0 Hz"),
        ({"fps": 30.0, "query_period": -0.5}, r"LoopConfig.query_period = -0.5; valid: > 0 s"),
    ],
)  # fmt: skip
def test_timing_combinations_that_would_not_follow_the_timestamps_are_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        LoopConfig(**kw)
    assert LoopConfig(fps=40.0, execute=20).query_period == 0.5  # the paper's pair fits 40 Hz data


def test_loop_refuses_a_bad_chunk():
    robot = MujocoRobot(height=24, width=32)
    try:
        with pytest.raises(ValueError, match="shape \\(5, 10\\); expected \\(30, 10\\)"):
            run_loop(robot, lambda obs: np.zeros((5, 10)), LoopConfig(fps=30.0, duration=0.5))
        with pytest.raises(TypeError, match="must be a LoopConfig"):
            run_loop(robot, _step_policy(), {"fps": 30})
    finally:
        robot.close()
