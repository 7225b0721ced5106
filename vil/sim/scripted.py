"""ACT's end-effector scripted policies and the record-by-replay protocol (ACT's sim code).
A waypoint script drives the mocap grippers of the end-effector model; the joint trajectory it produces
(with the *commanded* normalised gripper values) is then replayed as absolute joint actions in the
joint-control model from the same object pose, and the replay is what gets recorded."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from .constants import MOCAP_INIT_LEFT, MOCAP_INIT_QUAT, MOCAP_INIT_RIGHT
from .env import AlohaEnv

__all__ = ["ScriptedPolicy", "TransferCubeScript", "InsertionScript", "SCRIPTS", "Demo", "scripted_demo"]


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def axis_quat(axis: Sequence[float], degrees: float) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), math.radians(degrees))
    return q


@dataclass
class Waypoint:
    t: int
    xyz: np.ndarray
    quat: np.ndarray
    gripper: float


class ScriptedPolicy:
    """Linear interpolation between per-arm waypoints (xyz, quaternion component-wise, gripper)."""

    def __init__(self):
        self.left: list[Waypoint] = []
        self.right: list[Waypoint] = []

    def plan(self, env_state: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    @staticmethod
    def _interp(traj: list[Waypoint], t: int) -> np.ndarray:
        for a, b in zip(traj[:-1], traj[1:], strict=False):
            if a.t <= t < b.t:
                f = (t - a.t) / (b.t - a.t)
                break
        else:
            a = b = traj[-1]
            f = 0.0
        xyz = a.xyz + (b.xyz - a.xyz) * f
        quat = a.quat + (b.quat - a.quat) * f
        g = a.gripper + (b.gripper - a.gripper) * f
        return np.concatenate([xyz, quat, [g]])

    def __call__(self, t: int) -> np.ndarray:
        """16-D end-effector action at step t: left (xyz, quat, gripper), right (same)."""
        return np.concatenate([self._interp(self.left, t), self._interp(self.right, t)])


def _wp(t, xyz, quat, g) -> Waypoint:
    return Waypoint(t, np.asarray(xyz, float), np.asarray(quat, float), float(g))


class TransferCubeScript(ScriptedPolicy):
    def plan(self, env_state: np.ndarray) -> None:
        box = env_state[:3]
        pick = quat_mul(MOCAP_INIT_QUAT, axis_quat([0, 1, 0], -60))
        meet_left = axis_quat([1, 0, 0], 90)
        meet = np.array([0.0, 0.5, 0.25])
        L, R, q0 = MOCAP_INIT_LEFT, MOCAP_INIT_RIGHT, MOCAP_INIT_QUAT
        self.left = [
            _wp(0, L, q0, 0),  # sleep
            _wp(100, meet + [-0.1, 0, -0.02], meet_left, 1),  # approach the meeting point
            _wp(260, meet + [0.02, 0, -0.02], meet_left, 1),  # advance
            _wp(310, meet + [0.02, 0, -0.02], meet_left, 0),  # close
            _wp(360, meet + [-0.1, 0, -0.02], q0, 0),  # retreat
            _wp(400, meet + [-0.1, 0, -0.02], q0, 0),  # hold
        ]
        self.right = [
            _wp(0, R, q0, 0),
            _wp(90, box + [0, 0, 0.08], pick, 1),  # above the box
            _wp(130, box + [0, 0, -0.015], pick, 1),  # down
            _wp(170, box + [0, 0, -0.015], pick, 0),  # close
            _wp(200, meet + [0.05, 0, 0], pick, 0),  # towards the meeting point
            _wp(220, meet, pick, 0),
            _wp(310, meet, pick, 1),  # open
            _wp(360, meet + [0.1, 0, 0], pick, 1),  # retreat
            _wp(400, meet + [0.1, 0, 0], pick, 1),
        ]


class InsertionScript(ScriptedPolicy):
    """ACT's insertion script with two measured corrections for MuJoCo 3.x (defaults).

    In the joint-space replay the PD-controlled arms sag a few millimetres under gravity relative to
    the mocap-driven script, so with ACT's values (`lift_right=0.00715`, `insert_x=0.05`) the peg
    arrives 5-10 mm below the socket axis and stops at the pin's tip: 6/20 replays reach reward 4
    with MuJoCo 3.8.1 (EE model 18/20). Raising the peg hand (`lift_right=0.012`) and pushing 5 mm
    deeper (`insert_x=0.045`) gives 20/20; either change alone gives 9/20 and 17/20.
    Pass ACT's values to reproduce the original script.
    """

    def __init__(self, lift_right: float = 0.012, insert_x: float = 0.045):
        super().__init__()
        self.lift_right, self.insert_x = lift_right, insert_x

    def plan(self, env_state: np.ndarray) -> None:
        peg, socket = env_state[:3], env_state[7:10]
        pick_right = quat_mul(MOCAP_INIT_QUAT, axis_quat([0, 1, 0], -60))
        pick_left = quat_mul(MOCAP_INIT_QUAT, axis_quat([0, 1, 0], 60))
        meet = np.array([0.0, 0.5, 0.15])
        lift, ins = self.lift_right, self.insert_x
        L, R, q0 = MOCAP_INIT_LEFT, MOCAP_INIT_RIGHT, MOCAP_INIT_QUAT
        self.left = [
            _wp(0, L, q0, 0),
            _wp(120, socket + [0, 0, 0.08], pick_left, 1),
            _wp(170, socket + [0, 0, -0.03], pick_left, 1),
            _wp(220, socket + [0, 0, -0.03], pick_left, 0),
            _wp(285, meet + [-0.1, 0, 0], pick_left, 0),
            _wp(340, meet + [-ins, 0, 0], pick_left, 0),  # insert
            _wp(400, meet + [-ins, 0, 0], pick_left, 0),
        ]
        self.right = [
            _wp(0, R, q0, 0),
            _wp(120, peg + [0, 0, 0.08], pick_right, 1),
            _wp(170, peg + [0, 0, -0.03], pick_right, 1),
            _wp(220, peg + [0, 0, -0.03], pick_right, 0),
            _wp(285, meet + [0.1, 0, lift], pick_right, 0),
            _wp(340, meet + [ins, 0, lift], pick_right, 0),
            _wp(400, meet + [ins, 0, lift], pick_right, 0),
        ]


SCRIPTS: dict[str, type[ScriptedPolicy]] = {"transfer_cube": TransferCubeScript, "insertion": InsertionScript}


@dataclass
class Demo:
    """One recorded demonstration (a joint-space replay)."""

    seed: int
    object_pose: np.ndarray  # (env_state_dim,)
    qpos: np.ndarray  # (T, 14) observed before each action
    qvel: np.ndarray  # (T, 14)
    env_state: np.ndarray  # (T, env_state_dim)
    action: np.ndarray  # (T, 14) absolute joint targets + normalised gripper
    reward: np.ndarray  # (T,) reward stage after each action
    images: dict[str, np.ndarray] = field(default_factory=dict)  # cam -> (T, H, W, 3) uint8
    ee_max_reward: int = 0

    @property
    def max_reward(self) -> int:
        return int(self.reward.max()) if len(self.reward) else 0

    @property
    def success(self) -> bool:
        return self.max_reward >= 4


def ee_joint_trajectory(
    ee_env: AlohaEnv, seed: int, episode_len: int, script_kwargs: dict | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Run the script in the end-effector model: (joint trajectory (T, 14), object pose, max reward)."""
    obs = ee_env.reset(seed=seed)
    object_pose = obs["env_state"].copy()
    policy = SCRIPTS[ee_env.task.name](**(script_kwargs or {}))
    policy.plan(object_pose)
    g = ee_env.gripper
    traj, max_r = [], 0
    for t in range(episode_len):
        q = obs["qpos"].copy()
        ctrl = obs["gripper_ctrl"]
        q[6], q[13] = g.normalize(ctrl[0]), g.normalize(ctrl[2])  # the commanded, not measured, gripper
        traj.append(q)
        max_r = max(max_r, ee_env.step(policy(t)))
        obs = ee_env.observe()
    return np.asarray(traj), object_pose, max_r


def scripted_demo(
    joint_env: AlohaEnv,
    ee_env: AlohaEnv,
    seed: int,
    cameras: Sequence[str] = (),
    episode_len: int | None = None,
    on_step: Callable[[int], None] | None = None,
    script_kwargs: dict | None = None,
) -> Demo:
    """Script in the ee model, replay in the joint model from the same object pose, render `cameras`
    at every recorded step of the replay."""
    T = episode_len or joint_env.task.episode_len
    actions, object_pose, ee_max = ee_joint_trajectory(ee_env, seed, T, script_kwargs)
    obs = joint_env.reset(object_pose=object_pose)
    qpos, qvel, state, rew = [], [], [], []
    frames: dict[str, list[np.ndarray]] = {c: [] for c in cameras}
    for t in range(T):
        qpos.append(obs["qpos"])
        qvel.append(obs["qvel"])
        state.append(obs["env_state"])
        if cameras:
            for c, im in joint_env.render(cameras).items():
                frames[c].append(im)
        rew.append(joint_env.step(actions[t]))
        obs = joint_env.observe()
        if on_step is not None:
            on_step(t)
    return Demo(
        seed=seed,
        object_pose=object_pose,
        qpos=np.asarray(qpos),
        qvel=np.asarray(qvel),
        env_state=np.asarray(state),
        action=actions,
        reward=np.asarray(rew, np.int8),
        images={c: np.stack(v) for c, v in frames.items()},
        ee_max_reward=ee_max,
    )
