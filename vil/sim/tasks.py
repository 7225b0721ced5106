"""The two ALOHA tasks (task side of the framework): assets, object sampling, reward stages.
Rewards are computed from contacts between named geoms exactly as ACT / gym-aloha define them (ACT's sim
tasks), contact pairs matched unordered."""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from vil.core.errors import ConfigError

__all__ = ["Task", "TASKS", "get_task"]


def _pose(xyz) -> np.ndarray:
    return np.concatenate([np.asarray(xyz, float), [1.0, 0.0, 0.0, 0.0]])


@dataclass(frozen=True)
class Task:
    name: str
    joint_xml: str
    ee_xml: str
    egocentric: tuple[str, ...]  # wrist cameras the policy sees (the VIL authors' training cameras)
    exocentric: str = "left"  # the training view
    episode_len: int = 400
    eval_len: int = 400
    max_reward: int = 4
    # per object: (x range, y range, z); the env_state is their concatenated 7-D poses
    object_ranges: tuple = field(default=())

    @property
    def cameras(self) -> list[str]:
        """Training cameras in the authors' order (wrist first, exocentric last)."""
        return [*self.egocentric, self.exocentric]

    @property
    def env_state_dim(self) -> int:
        return 7 * len(self.object_ranges)

    def sample_objects(self, rng: np.random.Generator) -> np.ndarray:
        """Object poses (env_state) drawn uniformly from the task's ranges."""
        poses = []
        for (x0, x1), (y0, y1), z in self.object_ranges:
            poses.append(_pose([rng.uniform(x0, x1), rng.uniform(y0, y1), z]))
        return np.concatenate(poses)

    def reward(self, contacts: set[frozenset[str]]) -> int:
        raise NotImplementedError


def _touch(contacts: set[frozenset[str]], a: str, b: str) -> bool:
    return frozenset((a, b)) in contacts


class TransferCube(Task):
    def reward(self, contacts: set[frozenset[str]]) -> int:
        left = _touch(contacts, "red_box", "vx300s_left/10_left_gripper_finger")
        right = _touch(contacts, "red_box", "vx300s_right/10_right_gripper_finger")
        table = _touch(contacts, "red_box", "table")
        r = 0
        if right:
            r = 1
        if right and not table:
            r = 2
        if left:
            r = 3
        if left and not table:
            r = 4
        return r


SOCKET = [f"socket-{i}" for i in range(1, 5)]


class Insertion(Task):
    def reward(self, contacts: set[frozenset[str]]) -> int:
        left = any(_touch(contacts, "vx300s_left/10_left_gripper_finger", s) for s in SOCKET)
        right = _touch(contacts, "red_peg", "vx300s_right/10_right_gripper_finger")
        peg_table = _touch(contacts, "red_peg", "table")
        socket_table = any(_touch(contacts, s, "table") for s in SOCKET)
        peg_socket = any(_touch(contacts, "red_peg", s) for s in SOCKET)
        pin = _touch(contacts, "red_peg", "pin")
        r = 0
        if left and right:
            r = 1
        if left and right and not peg_table and not socket_table:
            r = 2
        if peg_socket and not peg_table and not socket_table:
            r = 3
        if pin:
            r = 4
        return r


TASKS: dict[str, Task] = {
    "transfer_cube": TransferCube(
        name="transfer_cube",
        joint_xml="bimanual_viperx_transfer_cube.xml",
        ee_xml="bimanual_viperx_end_effector_transfer_cube.xml",
        egocentric=("wrist",),
        object_ranges=(((0.0, 0.2), (0.4, 0.6), 0.05),),
    ),
    "insertion": Insertion(
        name="insertion",
        joint_xml="bimanual_viperx_insertion.xml",
        ee_xml="bimanual_viperx_end_effector_insertion.xml",
        egocentric=("wrist", "wrist2"),
        eval_len=700,  # the authors evaluate insertion for 700 steps
        object_ranges=(((0.1, 0.2), (0.4, 0.6), 0.05), ((-0.2, -0.1), (0.4, 0.6), 0.05)),
    ),
}


def get_task(name: str) -> Task:
    if name not in TASKS:
        raise ConfigError(f"unknown task {name!r}; valid tasks: {sorted(TASKS)}")
    return TASKS[name]


def contact_names(model: mujoco.MjModel, data: mujoco.MjData) -> set[frozenset[str]]:
    """The set of unordered geom-name pairs currently in contact."""
    out = set()
    for i in range(data.ncon):
        c = data.contact[i]
        out.add(frozenset((model.geom(c.geom1).name, model.geom(c.geom2).name)))
    return out
