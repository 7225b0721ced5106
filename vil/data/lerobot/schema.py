"""The LeRobotDataset v3.0 layout both directions share: the codebase version, the file path templates,
the feature keys a vil episode's fields map onto (ALOHA's names) and the per-frame bookkeeping features,
as lerobot 0.4.4 writes and reads them (datasets/utils.py, utils/constants.py)."""

from __future__ import annotations

from collections.abc import Mapping

__all__ = [
    "ACTION",
    "CODEBASE_VERSION",
    "DATA_PATH",
    "EPISODES_PATH",
    "FRAME_FEATURES",
    "IMAGE_PREFIX",
    "OPTIONAL",
    "STATE",
    "VIDEO_PATH",
    "camera_key",
]

CODEBASE_VERSION = "v3.0"
IMAGE_PREFIX = "observation.images."
STATE, ACTION = "observation.state", "action"
# vil episode field -> LeRobot feature (lerobot.utils.constants and its ALOHA datasets' names)
OPTIONAL = {
    "qvel": "observation.velocity",
    "env_state": "observation.environment_state",
    "reward": "next.reward",
}
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
# every frame's bookkeeping, appended after the dataset's own features (lerobot's DEFAULT_FEATURES)
FRAME_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


def camera_key(camera: str, cameras: Mapping[str, str] | None = None) -> str:
    """The LeRobot feature key of vil camera `camera`: `cameras[camera]`, else observation.images.<camera>."""
    return str((cameras or {}).get(camera) or IMAGE_PREFIX + camera)
