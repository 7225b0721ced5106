"""Fixed facts of ACT's bimanual ALOHA scene (ACT's sim code and scripted protocol)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

DT = 0.02  # control period (50 Hz)
PHYSICS_DT = 0.002  # MuJoCo default timestep of the gym-aloha XMLs
N_SUBSTEPS = 10  # physics steps per control step
EPISODE_LEN = 400  # steps recorded per scripted demo, both tasks

# Per arm: 6 joints + 2 finger slides.
START_ARM_POSE = np.array(
    [0, -0.96, 1.16, 0, -0.3, 0, 0.02239, -0.02239] * 2,
    dtype=np.float64,
)

# Initial mocap poses of the end-effector (scripting) model.
MOCAP_INIT_LEFT = np.array([-0.31718881, 0.5, 0.29525084])
MOCAP_INIT_RIGHT = np.array([0.31718881, 0.49999888, 0.29525084])
MOCAP_INIT_QUAT = np.array([1.0, 0.0, 0.0, 0.0])

TABLE_POS = np.array([0.0, 0.6, 0.0])
ARM_BASE_LEFT = np.array([-0.469, 0.5, 0.0])
ARM_BASE_RIGHT = np.array([0.469, 0.5, 0.0])


@dataclass(frozen=True)
class GripperCalibration:
    """Two-point linear map between the normalised gripper command and finger position.

    `open` / `closed` are the finger slide positions (m) for command 1 / 0. The simulation uses the
    ALOHA puppet's values; a handheld rig supplies its own from its calibration file.
    """

    open: float = 0.05800
    closed: float = 0.01844
    joint_open: float = 1.4910  # used only to normalise gripper velocities, as ACT does
    joint_closed: float = -0.6213

    def normalize(self, finger_pos: np.ndarray | float) -> np.ndarray | float:
        return (finger_pos - self.closed) / (self.open - self.closed)

    def unnormalize(self, command: np.ndarray | float) -> np.ndarray | float:
        return command * (self.open - self.closed) + self.closed

    def normalize_velocity(self, finger_vel: np.ndarray | float) -> np.ndarray | float:
        return finger_vel / (self.open - self.closed)


@functools.lru_cache(maxsize=1)
def sim_gripper_calibration() -> GripperCalibration:
    """The simulation's gripper constants: the `sim` rig of the `calibration` config group
    (`conf/calibration/sim.yaml`, its one source)."""
    from vil.core.config import group_option

    g = group_option("calibration", "sim")["gripper"]
    return GripperCalibration(open=float(g["finger_open"]), closed=float(g["finger_closed"]))


def __getattr__(name: str):  # PUPPET_GRIPPER: read from the config on first use, not at import
    if name == "PUPPET_GRIPPER":
        return sim_gripper_calibration()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
