"""Simulation: the ALOHA tasks, cameras and viewpoints, scripted demonstrations."""

from .cameras import NAMED_VIEWPOINTS, CameraPath, OrbitPath, StaticPath, Viewpoint, WobblePath, make_path
from .constants import DT, EPISODE_LEN, GripperCalibration
from .env import SEG_CLASSES, AlohaEnv, ViewpointError
from .tasks import TASKS, Task, get_task

__all__ = [
    "AlohaEnv",
    "CameraPath",
    "DT",
    "EPISODE_LEN",
    "GripperCalibration",
    "NAMED_VIEWPOINTS",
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
