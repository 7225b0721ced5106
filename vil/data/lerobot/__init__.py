"""LeRobotDataset v3.0 folders (what lerobot 0.4.x reads) written from vil datasets and read into them.

The layout, as lerobot 0.4.4 writes and reads it (datasets/utils.py, lerobot_dataset.py):
    meta/info.json        codebase_version "v3.0", fps, robot_type, features {key: dtype, shape, names
                          [, info: video.*]}, total_episodes/frames/tasks, chunks_size, the size at which
                          data / video files are closed, data_path / video_path templates, splits
    meta/tasks.parquet    the task strings (index) -> task_index
    meta/episodes/chunk-000/file-000.parquet   a row per episode: length, dataset_from/to_index, its
                          data/ and videos/<key>/ chunk and file indices, its from/to timestamps in each
                          video file, stats/<feature>/<stat>
    meta/stats.json       per feature: min max mean std count q01 q10 q50 q90 q99 (images per channel,
                          shape (3, 1, 1), in [0, 1])
    data/chunk-CCC/file-FFF.parquet            a row per frame (timestamp = frame_index / fps)
    videos/<key>/chunk-CCC/file-FFF.mp4        a stream per camera, episodes one after another
A vil episode maps onto LeRobot's ALOHA names: qpos -> observation.state, action -> action, qvel ->
observation.velocity, env_state -> observation.environment_state, reward -> next.reward, camera c ->
observation.images.<c> (`cameras` maps vil names onto other keys). What LeRobot has no field for goes
where it is carried along unread: info.json's "vil" block (each camera's key, role and parameters,
the action spec, the source's identity) and a `vil/attrs` column of the episodes table (each episode's
attributes: seed, success, per-episode camera parameters). Statistics are exact (uint8 histograms for
images, all frames; LeRobot samples and bins).

Import writes a vil dataset folder (episode files + manifest.json + dataset.json) rather than having
the data module read LeRobot folders directly: everything downstream of episode files (frame and
feature caches, integrity checks, the alignment preprocess, a run's dataset identity) then works
unchanged, and each video is decoded once, in order, instead of seeking into a GOP-coded stream for
every training sample. The cost is a second copy on disk.

Video goes through PyAV, the library LeRobot encodes and (as its `pyav` backend) decodes with; the
encodings are conf/video/*.yaml. Both directions write a new folder atomically (vil.core.io.atomic_dir) and
are idempotent: a rerun with the same inputs and settings finds the folder done; other settings are
refused rather than mixed into it. The modules, by job: `layout` (the v3.0 paths and feature keys),
`video`, `stats`, `writer` (export: vil -> LeRobot), `reader` (a folder's metadata; import: LeRobot -> vil).
"""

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
