"""Deployment: the `Robot` interface and the paper's real-world control loop.

Loop (the VIL paper's real-world protocol): every `query_period` (0.5 s) take an observation, predict a
chunk of `chunk` (30) relative end-effector actions, and execute the first `execute` (20) of them
by timestamp: action i is due at t_query + i * action_dt, so actions whose time has already passed
while the policy was thinking are skipped rather than executed late. Relative actions become
absolute with the pose at the query (T_query A_i); gripper widths go through the rig's speed limit
(vil.hardware.actions.limit_speed) before they reach the gripper. Every query's latency and every
skipped action is recorded.

`MujocoRobot` drives one arm of the ALOHA end-effector scene (mocap pose control, no IK) as the
test double behind the same interface a real driver (e.g. a JAKA arm + Robotiq 2F-85 over their
SDKs) implements: observe / command_pose / command_gripper / now / sleep_until.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from vil.hardware.actions import limit_speed, vec_to_pose
from vil.hardware.calibration import RigCalibration, load_calibration

__all__ = ["Robot", "Observation", "MujocoRobot", "LoopConfig", "run_loop", "policy_fn_from_run"]


@dataclass
class Observation:
    t: float
    images: dict[str, np.ndarray]
    ee_pose: np.ndarray  # (4, 4) base-from-TCP
    gripper_width: float  # m


class Robot(Protocol):
    def observe(self) -> Observation: ...
    def command_pose(self, pose: np.ndarray) -> None: ...
    def command_gripper(self, width: float) -> None: ...
    def now(self) -> float: ...
    def sleep_until(self, t: float) -> None: ...


class MujocoRobot:
    """The right arm of the ALOHA end-effector scene as a pose-controlled robot with a 2-finger gripper."""

    def __init__(self, task: str = "transfer_cube", cameras=("wrist", "left"), height=96, width=128,
                 rig: RigCalibration | str = "sim", seed: int = 0, settle_steps: int = 100):  # fmt: skip
        from vil.sim import AlohaEnv
        from vil.sim.constants import DT

        self.rig = rig if isinstance(rig, RigCalibration) else load_calibration(rig)
        self.env = AlohaEnv(task, control="ee", height=height, width=width)
        self.cameras, self.dt = list(cameras), DT
        self.env.reset(seed=seed)
        import mujoco

        self._body = mujoco.mj_name2id(self.env.model, mujoco.mjtObj.mjOBJ_BODY, "vx300s_right/gripper_link")
        self._grip_offset = None
        obs = self.env.observe()
        self._a = np.concatenate([obs["mocap_pose_left"], [1.0], obs["mocap_pose_right"], [1.0]])
        for _ in range(settle_steps):  # the arm starts away from its mocap target: let the weld pull it in
            self.env.step(self._a)
        self._t0 = self.env.t
        self.observe()  # fixes the link → target offset on the settled arm

    def now(self) -> float:
        return (self.env.t - self._t0) * self.dt

    def observe(self) -> Observation:
        from scipy.spatial.transform import Rotation

        o = self.env.observe()
        d = self.env.data
        # the measured pose of the gripper link (what a robot reports), in the frame of the commanded
        # mocap target: the weld's fixed offset between the two is removed once, at start-up
        T = np.eye(4)
        T[:3, :3] = d.xmat[self._body].reshape(3, 3)
        T[:3, 3] = d.xpos[self._body]
        if self._grip_offset is None:
            p = o["mocap_pose_right"]
            M = np.eye(4)
            M[:3, :3] = Rotation.from_quat(p[3:7], scalar_first=True).as_matrix()
            M[:3, 3] = p[:3]
            self._grip_offset = np.linalg.inv(T) @ M
        T = T @ self._grip_offset
        width = float(o["qpos"][13]) * self.rig.gripper.stroke
        return Observation(self.now(), self.env.render(self.cameras), T, width)

    def command_pose(self, pose: np.ndarray) -> None:
        from scipy.spatial.transform import Rotation

        self._a[8:11] = pose[:3, 3]
        self._a[11:15] = Rotation.from_matrix(pose[:3, :3]).as_quat(scalar_first=True)

    def command_gripper(self, width: float) -> None:
        self._a[15] = float(np.clip(width / self.rig.gripper.stroke, 0.0, 1.0))

    def sleep_until(self, t: float) -> None:
        while self.now() + 1e-9 < t:
            self.env.step(self._a)

    def close(self) -> None:
        self.env.close()


@dataclass(frozen=True)
class LoopConfig:
    query_period: float = 0.5
    chunk: int = 30
    execute: int = 20
    duration: float = 10.0

    @property
    def action_dt(self) -> float:
        return self.query_period / self.execute


@dataclass
class LoopLog:
    queries: list[dict[str, Any]] = field(default_factory=list)
    commands: list[tuple[float, np.ndarray, float]] = field(default_factory=list)  # (t, pose, width)
    skipped: int = 0


def run_loop(
    robot: Robot,
    policy: Callable[[Observation], np.ndarray],
    cfg: LoopConfig = LoopConfig(),
    rig: RigCalibration | None = None,
) -> LoopLog:
    """policy(obs) → (chunk, 10) relative actions (xyz + 6-D rotation + normalised gripper)."""
    if cfg.execute > cfg.chunk:
        raise ValueError(f"execute ({cfg.execute}) must not exceed the chunk ({cfg.chunk})")
    rig = rig or getattr(robot, "rig", None) or load_calibration("sim")
    log = LoopLog()
    t_end = robot.now() + cfg.duration
    width = None
    while robot.now() < t_end:
        obs = robot.observe()
        t_q = obs.t
        wall = time.perf_counter()
        rel = np.asarray(policy(obs), float)
        latency = time.perf_counter() - wall
        if rel.shape != (cfg.chunk, 10):
            raise ValueError(f"policy returned a chunk of shape {rel.shape}; expected ({cfg.chunk}, 10)")
        poses = obs.ee_pose[None] @ vec_to_pose(rel[:, :9])
        width = obs.gripper_width if width is None else width
        widths = limit_speed(
            np.clip(rel[:, 9], 0, 1) * rig.gripper.stroke, width, rig.gripper.speed_limit, cfg.action_dt
        )
        done = robot.now()  # on a real robot time has moved on during inference
        n_skip = 0
        for i in range(cfg.execute):
            due = t_q + i * cfg.action_dt
            if due < done - 1e-9:
                n_skip += 1
                continue
            robot.sleep_until(due)
            robot.command_pose(poses[i])
            robot.command_gripper(widths[i])
            width = widths[i]
            log.commands.append((due, poses[i], float(widths[i])))
        log.skipped += n_skip
        log.queries.append(
            {"t": t_q, "latency_s": latency, "skipped": n_skip, "pose": obs.ee_pose, "chunk": rel}
        )
        robot.sleep_until(t_q + cfg.query_period)
    return log


def policy_fn_from_run(
    run_dir: str,
    rig: RigCalibration | str,
    slot_to_camera: dict[str, str] | None = None,
    trust_pickle: bool = False,
) -> Callable[[Observation], np.ndarray]:
    """A trained handheld run (vil.train on data=handheld) as the loop's policy function; `rig` gives
    the stroke that normalises the measured jaw width into the policy's gripper state. The policy file
    is read without unpickling code unless `trust_pickle` (vil.train.load_policy)."""
    import torch

    from vil.train import load_policy

    policy, norm, run = load_policy(run_dir, trust_pickle=trust_pickle)
    spec = run["dataset"]["action_spec"]
    if spec.get("frame") != "relative_to_current":
        raise ValueError(
            f"{run_dir}: actions are {spec.get('frame', 'absolute')!r}, the loop needs relative ones"
        )
    rig = rig if isinstance(rig, RigCalibration) else load_calibration(rig)
    cams = slot_to_camera or {c: c for c in policy.encoder.cameras}
    g = spec["gripper_indices"][0]

    @torch.no_grad()
    def fn(obs: Observation) -> np.ndarray:
        x = {
            s: torch.from_numpy(obs.images[c]).permute(2, 0, 1)[None].float().div(255)
            for s, c in cams.items()
        }
        width = obs.gripper_width / rig.gripper.stroke
        q = norm.norm_qpos(torch.tensor([[width]], dtype=torch.float32))
        a = norm.unnorm_action(policy.control_chunk(x, q, "image"))[0].numpy()
        a[:, g] = np.clip(a[:, g], 0, 1)
        return a

    return fn
