"""The real-world control loop on the MuJoCo robot: timing, relative → absolute poses, gripper limit."""

from __future__ import annotations

import numpy as np
import pytest

from vil.hardware.actions import pose_to_vec, vec_to_pose
from vil.hardware.deploy import LoopConfig, MujocoRobot, run_loop


def _step_policy(dx=0.002, close_at=1.0):
    """Every chunk: move +x by dx per action in the current EE frame; close the gripper after close_at s."""

    def fn(obs):
        rel = np.tile(pose_to_vec(np.eye(4)), (30, 1))
        rel[:, 0] = dx * (1 + np.arange(30))
        g = 0.0 if obs.t >= close_at else 1.0
        return np.c_[rel, np.full(30, g)]

    return fn


def test_loop_queries_on_time_and_executes_relative_chunks():
    robot = MujocoRobot(height=48, width=64)
    try:
        x0 = robot.observe().ee_pose.copy()
        log = run_loop(robot, _step_policy(), LoopConfig(duration=2.0))
        assert [round(q["t"], 3) for q in log.queries] == [0.0, 0.5, 1.0, 1.5]
        assert len(log.commands) == 4 * 20 and log.skipped == 0  # simulated time waits for the policy
        dt = np.diff([c[0] for c in log.commands])
        assert np.allclose(dt[:19], 0.025)  # 20 actions per 0.5 s, by timestamp
        # each chunk is relative to the *measured* pose at its query (exactly), ...
        for k, q in enumerate(log.queries):
            for i in range(20):
                want = q["pose"] @ vec_to_pose(q["chunk"][i, :9])
                assert np.abs(log.commands[20 * k + i][1] - want).max() < 1e-12
        # ... and the arm follows: +x along its own axis. The soft mocap weld lags and sags under
        # gravity (measured: 9.4 of the 16 cm commanded, 5.6 cm of sag), and since every chunk
        # restarts from where the arm really is, lag and sag add up: the test double is compliant,
        # a position-controlled arm is not.
        moved = np.linalg.inv(x0) @ robot.observe().ee_pose
        assert 0.06 < moved[0, 3] <= 0.16 + 1e-3 and abs(moved[1, 3]) < 0.005
        widths = np.array([c[2] for c in log.commands])
        stroke, vmax = robot.rig.gripper.stroke, robot.rig.gripper.speed_limit
        assert np.abs(np.diff(widths)).max() <= vmax * 0.025 + 1e-9  # the 2F-85 limit holds
        assert widths[-1] < 0.2 * stroke  # and the close completes within the second
        assert all(q["latency_s"] >= 0 for q in log.queries)
    finally:
        robot.close()


def test_loop_refuses_a_bad_chunk():
    robot = MujocoRobot(height=24, width=32)
    try:
        with pytest.raises(ValueError, match="shape \\(5, 10\\); expected \\(30, 10\\)"):
            run_loop(robot, lambda obs: np.zeros((5, 10)), LoopConfig(duration=0.5))
        with pytest.raises(ValueError, match="execute \\(40\\) must not exceed the chunk \\(30\\)"):
            run_loop(robot, _step_policy(), LoopConfig(execute=40))
    finally:
        robot.close()
