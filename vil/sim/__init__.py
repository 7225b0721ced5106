"""Simulation: the ALOHA tasks, cameras and viewpoints, scripted demonstrations."""

from .cameras import CameraPath, OrbitPath, StaticPath, Viewpoint, WobblePath, make_path, named_viewpoints
from .constants import DT, EPISODE_LEN, GripperCalibration
from .env import SEG_CLASSES, AlohaEnv, ViewpointError
from .tasks import TASKS, Task, get_task

__all__ = [
    "AlohaEnv",
    "CameraPath",
    "DT",
    "EPISODE_LEN",
    "GripperCalibration",
    "named_viewpoints",
    "OrbitPath",
    "SEG_CLASSES",
    "StaticPath",
    "TASKS",
    "Task",
    "Viewpoint",
    "ViewpointError",
    "WobblePath",
    "get_task",
    "make_path",
]


def __getattr__(name: str):  # NAMED_VIEWPOINTS (vil.sim.cameras): from the configs, on first use
    if name == "NAMED_VIEWPOINTS":
        return dict(named_viewpoints())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
