"""LeRobotDataset v3.0 folders (what lerobot 0.4.x reads) written from vil datasets and read into them.
`export_lerobot` (writer) and `import_lerobot` (reader) share the v3.0 layout (schema: paths, feature
keys, ALOHA's names), exact statistics (dataset_stats) and PyAV video (video, conf/video/); what LeRobot
has no field for travels unread in info.json's `vil` block and the episodes table's `vil/attrs` column,
so a dataset exported and imported comes back whole. An import writes a vil dataset folder rather than
the data module reading LeRobot folders, so everything downstream of episode files works unchanged and
each video is decoded once, in order, at the cost of a second copy on disk. Both directions write a new
folder atomically and are idempotent: a rerun with the same settings finds it done, other settings are
refused. The layout and the commands: docs/lerobot.md."""

from vil.data.lerobot.reader import LeRobotFolder, import_lerobot
from vil.data.lerobot.schema import CODEBASE_VERSION, camera_key
from vil.data.lerobot.video import VideoSpec
from vil.data.lerobot.writer import DTYPES, export_lerobot

__all__ = [
    "CODEBASE_VERSION",
    "DTYPES",
    "VideoSpec",
    "LeRobotFolder",
    "export_lerobot",
    "import_lerobot",
    "camera_key",
]
