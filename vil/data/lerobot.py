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
encodings are conf/video/*.yaml. Both directions write a new folder atomically (vil.io.atomic_dir) and
are idempotent: a rerun with the same inputs and settings finds the folder done; other settings are
refused rather than mixed into it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from vil.data.dataset import load_dataset_info
from vil.data.episode import CODECS, EpisodeReader, write_episode
from vil.io import atomic_dir, read_json, read_parquet

__all__ = [
    "CODEBASE_VERSION",
    "DTYPES",
    "VideoSpec",
    "LeRobotFolder",
    "export_lerobot",
    "import_lerobot",
    "camera_key",
]

log = logging.getLogger(__name__)

CODEBASE_VERSION = "v3.0"
DTYPES = ("float32", "float64")
EXPORT_VERSION = 1  # of what vil writes into a LeRobot folder (the "vil" block's layout)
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
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def camera_key(camera: str, cameras: Mapping[str, str] | None = None) -> str:
    """The LeRobot feature key of vil camera `camera`: `cameras[camera]`, else observation.images.<camera>."""
    return str((cameras or {}).get(camera) or IMAGE_PREFIX + camera)


# ------------------------------------------------------------------------------------------- video
@dataclass(frozen=True)
class VideoSpec:
    """How a camera's frames are encoded (conf/video/<name>.yaml)."""

    name: str
    codec: str
    pix_fmt: str
    lossless: bool
    options: dict[str, str] = field(default_factory=dict)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> VideoSpec:
        import av

        spec = cls(
            name=str(cfg["name"]),
            codec=str(cfg["codec"]),
            pix_fmt=str(cfg["pix_fmt"]),
            lossless=bool(cfg["lossless"]),
            options={str(k): str(v) for k, v in (cfg.get("options") or {}).items()},
        )
        try:
            av.codec.Codec(spec.codec, "w")
        except Exception:
            valid = sorted(c for c in av.codecs_available if _encodes_video(c))
            raise ValueError(
                f"video codec {spec.codec!r} (video={spec.name}) is not an encoder of this PyAV build; "
                f"valid video encoders: {valid}"
            ) from None
        return spec


def _encodes_video(name: str) -> bool:
    import av

    try:
        return av.codec.Codec(name, "w").type == "video"
    except Exception:
        return False


class _VideoWriter:
    """One camera's mp4 files, LeRobot's way: each episode encoded on its own (so it starts on a keyframe
    and its size is known), then its packets copied onto the end of the current file, shifted to follow
    the frames before it (frame k of a file at k / fps); the next file is begun once the current one
    would reach `max_mb` (lerobot_dataset.py::_save_episode_video's rule)."""

    def __init__(self, root: Path, key: str, fps: int, spec: VideoSpec, max_mb: float, chunks_size: int):
        self.root, self.key, self.fps, self.spec = root, key, fps, spec
        self.max_bytes, self.chunks_size = max_mb * 1024**2, chunks_size
        self.chunk, self.file, self.frames, self.bytes = 0, 0, 0, 0
        self.container = self.stream = None

    @property
    def path(self) -> Path:
        rel = VIDEO_PATH.format(video_key=self.key, chunk_index=self.chunk, file_index=self.file)
        return self.root / rel

    def write_episode(self, frames: np.ndarray) -> dict[str, Any]:
        """Append (T, H, W, 3) uint8 frames; returns the episode's videos/<key>/* columns."""
        import av

        part = self.root / f"{self.key}.episode.mp4"
        self._encode(part, frames)
        size = part.stat().st_size
        if self.container is not None and self.bytes + size >= self.max_bytes:
            self.close()
            self.file += 1
            if self.file == self.chunks_size:
                self.chunk, self.file = self.chunk + 1, 0
        start = self.frames
        with av.open(str(part)) as src:
            ist = src.streams.video[0]
            if self.container is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self.container = av.open(str(self.path), "w", options={"movflags": "faststart"})
                self.stream = self.container.add_stream_from_template(ist, opaque=True)
                self.stream.time_base = ist.time_base
                self.frames = self.bytes = start = 0
            shift = round(Fraction(start, self.fps) / ist.time_base)
            for packet in src.demux(ist):
                if packet.dts is None:  # the demuxer's flush packet
                    continue
                packet.pts, packet.dts = packet.pts + shift, packet.dts + shift
                packet.stream = self.stream
                self.container.mux(packet)
        part.unlink()
        self.frames += len(frames)
        self.bytes += size
        p = f"videos/{self.key}/"
        return {
            p + "chunk_index": self.chunk,
            p + "file_index": self.file,
            p + "from_timestamp": start / self.fps,
            p + "to_timestamp": self.frames / self.fps,
        }

    def _encode(self, path: Path, frames: np.ndarray) -> None:
        import av

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its settings on stderr unless told not to
        with av.open(str(path), "w") as c:
            stream = c.add_stream(self.spec.codec, self.fps, options=self.spec.options)
            stream.pix_fmt = self.spec.pix_fmt
            stream.height, stream.width = frames.shape[1:3]
            stream.time_base = Fraction(1, self.fps)
            for k, im in enumerate(frames):
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(im), format="rgb24")
                frame.pts, frame.time_base = k, Fraction(1, self.fps)
                c.mux(stream.encode(frame))
            c.mux(stream.encode())

    def close(self) -> None:
        if self.container is not None:
            self.container.close()
            self.container = self.stream = None


def _video_info(path: Path) -> dict[str, Any]:
    """The `info` block LeRobot records for a video feature (video_utils.get_video_info's fields)."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return {
            "video.height": s.height,
            "video.width": s.width,
            "video.codec": s.codec_context.codec.canonical_name,
            "video.pix_fmt": s.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(s.base_rate),
            "video.channels": 3,
            "has_audio": False,
        }


class _VideoReader:
    """One camera's frames, episode by episode: decodes its mp4 files in order, reopening a file only
    when an episode starts before the decoder's position."""

    def __init__(self, root: Path, template: str, key: str, fps: int):
        self.root, self.template, self.key, self.fps = root, template, key, fps
        self.tol = 0.5 / fps  # frames sit at k / fps: anything nearer to one frame time is that frame
        self.at: tuple[int, int] | None = None
        self.frames: Iterator | None = None
        self.pending = None  # (time, frame) decoded but not yet used
        self.container = None

    def _open(self, chunk: int, file: int) -> None:
        import av

        self.close()
        path = self.root / self.template.format(video_key=self.key, chunk_index=chunk, file_index=file)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: video file of {self.key} missing (episodes table names it)")
        self.container = av.open(str(path))
        self.frames = (
            (float(f.pts * f.time_base), f) for f in self.container.decode(self.container.streams.video[0])
        )
        self.at, self.pending = (chunk, file), None

    def episode(self, ep: int, chunk: int, file: int, start: float, n: int) -> np.ndarray:
        """Frames start, start + 1/fps, ... (n of them) of file (chunk, file): (n, H, W, 3) uint8."""
        if self.at != (chunk, file) or (self.pending is not None and self.pending[0] > start + self.tol):
            self._open(chunk, file)
        out = []
        while len(out) < n:
            item = self.pending if self.pending is not None else next(self.frames, None)
            self.pending = None
            if item is None:
                raise ValueError(
                    f"episode {ep}: {self.key} ends after {len(out)} of its {n} frames "
                    f"(file {self.at}, from_timestamp {start:.4f} s)"
                )
            t, frame = item
            want = start + len(out) / self.fps
            if t < want - self.tol:
                continue  # an earlier episode's frame
            if t > want + self.tol:
                raise ValueError(
                    f"episode {ep}: {self.key} has no frame at {want:.4f} s (next one at {t:.4f} s): "
                    f"the video does not hold a frame every 1/{self.fps} s"
                )
            out.append(frame.to_ndarray(format="rgb24"))
        return np.stack(out)

    def close(self) -> None:
        if self.container is not None:
            self.container.close()
            self.container = None


# ------------------------------------------------------------------------------------------- stats
def _vector_stats(x: np.ndarray) -> dict[str, list]:
    """min max mean std count q01..q99 over the frames (axis 0) of (N, D) values, as LeRobot lists them."""
    x = x.reshape(len(x), -1)
    out = {
        "min": x.min(0).tolist(),
        "max": x.max(0).tolist(),
        "mean": x.mean(0, dtype=np.float64).tolist(),
        "std": x.std(0, dtype=np.float64).tolist(),
        "count": [len(x)],
    }
    qs = np.quantile(x.astype(np.float64), QUANTILES, axis=0)
    out.update({_qname(q): v.tolist() for q, v in zip(QUANTILES, qs, strict=True)})
    return out


def _qname(q: float) -> str:
    return f"q{round(q * 100):02d}"


def _histogram(frames: np.ndarray) -> np.ndarray:
    """(3, 256) per-channel counts of (T, H, W, 3) uint8 frames."""
    return np.stack([np.bincount(frames[..., c].ravel(), minlength=256) for c in range(3)])


def _image_stats(hist: np.ndarray, n_frames: int) -> dict[str, list]:
    """Per-channel stats in [0, 1], shaped (3, 1, 1) as LeRobot's, exact from the pixel histogram."""
    v = np.arange(256) / 255.0
    n = hist.sum(1)
    mean = hist @ v / n
    std = np.sqrt(np.maximum(hist @ v**2 / n - mean**2, 0.0))
    cdf = np.cumsum(hist, 1) / n[:, None]
    nz = hist > 0

    def col(a) -> list:
        return np.asarray(a, np.float64).reshape(3, 1, 1).tolist()

    out = {
        "min": col([v[np.argmax(nz[c])] for c in range(3)]),
        "max": col([v[255 - np.argmax(nz[c, ::-1])] for c in range(3)]),
        "mean": col(mean),
        "std": col(std),
        "count": [int(n_frames)],
    }
    for q in QUANTILES:  # the lower quantile (inverted CDF) of the pixel values
        out[_qname(q)] = col([v[np.searchsorted(cdf[c], q)] for c in range(3)])
    return out


# ------------------------------------------------------------------------------------------ export
@dataclass
class _Source:
    """What an export reads from a vil dataset folder."""

    root: Path
    episodes: list[Path]
    cameras: list[str]
    fps: int
    task: str
    spec: dict[str, Any]
    identity: dict[str, Any]
    optional: list[str]  # the OPTIONAL fields every episode holds
    names: dict[str, list[str] | None]


def _source(root: Path) -> _Source:
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such vil dataset folder (record one: python -m vil.collect ...)")
    info = load_dataset_info(root)
    manifest = read_json(root / "manifest.json")
    with EpisodeReader(info.episodes[0]) as r:
        attrs = r.attrs
        qpos_dim, act_dim = r.qpos.shape[1], r.action.shape[1]
    cams = list(info.identity.get("cameras") or info.cameras)  # the recorded order (HDF5 lists by name)
    fps_f = float(manifest.get("fps") or info.identity.get("fps") or 1.0 / float(attrs.get("dt", 0.02)))
    fps = round(fps_f)
    if abs(fps - fps_f) > 1e-3 * fps_f:
        log.warning("%s: %.3f fps rounded to %d (LeRobot's fps is an integer)", root, fps_f, fps)
    optional = ["qvel", "env_state", "reward"]  # qvel always (vil episodes hold it); the others if all do
    for p in info.episodes:
        with EpisodeReader(p) as r:
            optional = [f for f in optional if f == "qvel" or getattr(r, f) is not None]
    spec = attrs.get("spec") or {}
    names = {
        STATE: _names((spec.get("qpos") or {}).get("names"), qpos_dim),
        ACTION: _names((spec.get("action") or info.action_spec).get("names"), act_dim),
    }
    names[OPTIONAL["qvel"]] = names[STATE]
    return _Source(root, info.episodes, cams, fps, str(attrs.get("task") or manifest.get("task", "")),
                   {"action": info.action_spec, **spec}, info.identity, optional, names)  # fmt: skip


def _names(names: Sequence[str] | None, dim: int) -> list[str] | None:
    return [str(n) for n in names] if names is not None and len(names) == dim else None


def _file_id(p: Path) -> list:
    st = p.stat()
    return [p.name, st.st_size, int(st.st_mtime)]


def export_lerobot(
    source: str | Path,
    out: str | Path,
    *,
    repo_id: str,
    video: Mapping[str, Any] | VideoSpec,
    cameras: Mapping[str, str] | None = None,
    egocentric: Sequence[str] = (),
    task_text: str | None = None,
    robot_type: str | None = "aloha",
    dtype: str = "float32",
    chunks_size: int = 1000,
    data_files_size_in_mb: float = 100,
    video_files_size_in_mb: float = 200,
    progress: bool = True,
) -> dict[str, Any]:
    """Write the vil dataset at `source` as a new LeRobotDataset v3.0 folder `out`; returns a summary
    (episodes, frames, seconds, `done_before` when `out` already held this very export)."""
    if dtype not in DTYPES:
        raise ValueError(f"unknown dtype {dtype!r} (format.dtype); valid dtypes: {list(DTYPES)}")
    spec = video if isinstance(video, VideoSpec) else VideoSpec.from_config(video)
    src = _source(Path(source))
    cameras = dict(cameras or {})
    if unknown := sorted(set(cameras) - set(src.cameras)):
        raise ValueError(
            f"unknown camera(s) {unknown} in format.cameras: {src.root} records the cameras {src.cameras}"
        )
    keys = {c: camera_key(c, cameras) for c in src.cameras}
    if bad := [k for k in keys.values() if "/" in k]:
        raise ValueError(f"LeRobot feature keys may not contain '/': {bad} (format.cameras)")
    out = Path(out)
    identity = {
        "version": EXPORT_VERSION,
        "source": {"dataset": src.identity, "episodes": [_file_id(p) for p in src.episodes]},
        "repo_id": repo_id,
        "video": asdict(spec),
        "cameras": keys,
        "task_text": task_text or src.task,
        "robot_type": robot_type,
        "dtype": dtype,
        "files": [chunks_size, data_files_size_in_mb, video_files_size_in_mb],
    }
    if out.exists():
        return _done_before(out, identity)
    t0 = time.perf_counter()
    with atomic_dir(out) as tmp:
        n_frames = _LeRobotWriter(tmp, src, spec, keys, set(egocentric), identity, progress).write()
    wall = time.perf_counter() - t0
    return {"out": str(out), "episodes": len(src.episodes), "frames": n_frames, "seconds": wall,
            "done_before": False}  # fmt: skip


def _done_before(out: Path, identity: dict[str, Any]) -> dict[str, Any]:
    """The summary of an export `out` already holds with this identity; any other content is refused."""
    try:
        info = read_json(out / "meta" / "info.json")
        old = info.get("vil", {}).get("export")
    except (OSError, ValueError):
        info, old = {}, None
    if old == json.loads(json.dumps(identity)):
        return {"out": str(out), "episodes": info["total_episodes"], "frames": info["total_frames"],
                "seconds": 0.0, "done_before": True}  # fmt: skip
    if old is None:
        raise FileExistsError(
            f"{out} exists and is not a LeRobotDataset exported by vil: choose another format.out"
        )
    diff = [k for k in identity if old.get(k) != json.loads(json.dumps(identity[k]))]
    raise FileExistsError(
        f"{out} holds an export with other inputs or settings (differs in {diff}); choose another "
        "format.out, or remove the folder to write it again"
    )


class _LeRobotWriter:
    """Fills an empty folder with the LeRobot layout of a vil dataset."""

    def __init__(self, root: Path, src: _Source, spec: VideoSpec, keys: dict[str, str], ego: set[str],
                 identity: dict[str, Any], progress: bool):  # fmt: skip
        self.root, self.src, self.spec, self.keys, self.ego = root, src, spec, keys, ego
        self.identity, self.progress = identity, progress
        self.dtype = np.dtype(identity["dtype"])
        self.chunks_size, self.data_mb, self.video_mb = identity["files"]
        self.features: dict[str, dict[str, Any]] = {}

    def write(self) -> int:
        import pyarrow as pa
        import pyarrow.parquet as pq
        from tqdm import tqdm

        src, fps = self.src, self.src.fps
        videos = {c: _VideoWriter(self.root, k, fps, self.spec, self.video_mb, self.chunks_size)
                  for c, k in self.keys.items()}  # fmt: skip
        data = _ParquetFiles(self.root, DATA_PATH, self.data_mb, self.chunks_size)
        rows: list[dict[str, Any]] = []
        columns: dict[str, list[np.ndarray]] = {}  # every frame's values, for the dataset's stats
        hists = {c: np.zeros((3, 256), np.int64) for c in self.keys}
        shapes: dict[str, tuple[int, ...]] = {}
        total = 0
        try:
            for e, path in enumerate(tqdm(src.episodes, desc=f"lerobot {src.root.name}",
                                          disable=not self.progress, leave=False)):  # fmt: skip
                with EpisodeReader(path) as r:
                    frame_cols = self._frame_columns(r, e, total)
                    T = len(r)
                    row = {"episode_index": e, "tasks": [self.identity["task_text"]], "length": T}
                    row.update(data.write(self._table(frame_cols)))
                    row.update({"dataset_from_index": total, "dataset_to_index": total + T})
                    stats = {k: _vector_stats(v) for k, v in frame_cols.items()}
                    for cam, key in self.keys.items():
                        frames = r.images(cam).all()
                        shapes[cam] = frames.shape[1:]
                        row.update(videos[cam].write_episode(frames))
                        h = _histogram(frames)
                        hists[cam] += h
                        stats[key] = _image_stats(h, T)
                    row.update({f"stats/{k}/{s}": v for k, st in stats.items() for s, v in st.items()})
                    row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
                    row["vil/attrs"] = json.dumps(r.attrs, default=_jsonable)
                for k, v in frame_cols.items():
                    columns.setdefault(k, []).append(v)
                rows.append(row)
                total += T
        finally:
            data.close()
            for v in videos.values():
                v.close()
        self._features(shapes)
        stats = {k: _vector_stats(np.concatenate(v)) for k, v in columns.items()}
        stats.update({self.keys[c]: _image_stats(h, total) for c, h in hists.items()})
        path = self.root / EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(rows), path, compression="snappy")
        self._tasks()
        (self.root / "meta" / "stats.json").write_text(json.dumps(_ordered(stats, self.features), indent=4))
        (self.root / "meta" / "info.json").write_text(json.dumps(self._info(len(rows), total), indent=4))
        return total

    def _frame_columns(self, r: EpisodeReader, e: int, first: int) -> dict[str, np.ndarray]:
        """The episode's parquet columns: (T, D) arrays, (T,) for one-value features."""
        T, dt = len(r), self.dtype
        cols = {STATE: np.asarray(r.qpos, dt), ACTION: np.asarray(r.action, dt)}
        for fld in self.src.optional:
            v = getattr(r, fld)
            cols[OPTIONAL[fld]] = np.asarray(v, np.float32 if fld == "reward" else dt)
        t = np.arange(T)
        cols.update({"timestamp": (t / self.src.fps).astype(np.float32), "frame_index": t,
                     "episode_index": np.full(T, e), "index": first + t, "task_index": np.zeros(T, np.int64)})  # fmt: skip
        return cols

    def _table(self, cols: dict[str, np.ndarray]):
        import pyarrow as pa

        arrays = {}
        for k, v in cols.items():
            if v.ndim == 1:
                arrays[k] = pa.array(v)
            else:
                arrays[k] = pa.FixedSizeListArray.from_arrays(pa.array(v.ravel()), v.shape[1])
        return pa.table(arrays)

    def _features(self, shapes: dict[str, tuple[int, ...]]) -> None:
        """info.json's features, in LeRobot's order: the dataset's own, then the per-frame bookkeeping."""
        dt = str(self.dtype)
        with EpisodeReader(self.src.episodes[0]) as r:
            dims = {STATE: r.qpos.shape[1], ACTION: r.action.shape[1],
                    OPTIONAL["qvel"]: r.qvel.shape[1]}  # fmt: skip
            if r.env_state is not None:
                dims[OPTIONAL["env_state"]] = r.env_state.shape[1]
        f: dict[str, dict[str, Any]] = {}
        for key in (STATE, ACTION, *(OPTIONAL[x] for x in self.src.optional)):
            if key == OPTIONAL["reward"]:
                f[key] = {"dtype": "float32", "shape": [1], "names": None}
            else:
                f[key] = {"dtype": dt, "shape": [dims[key]], "names": self.src.names.get(key)}
        for cam, key in self.keys.items():
            first = self.root / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)
            f[key] = {"dtype": "video", "shape": list(shapes[cam]), "names": ["height", "width", "channels"],
                      "info": _video_info(first)}  # fmt: skip
        self.features = {**f, **FRAME_FEATURES}

    def _tasks(self) -> None:
        import pandas as pd

        df = pd.DataFrame({"task_index": [0]}, index=[self.identity["task_text"]])
        df.to_parquet(self.root / "meta" / "tasks.parquet")

    def _info(self, episodes: int, frames: int) -> dict[str, Any]:
        src = self.src
        with EpisodeReader(src.episodes[0]) as r:
            params = r.attrs.get("cameras") or {}
        cams = {
            c: {"key": k, "role": "egocentric" if c in self.ego else "exocentric",
                "params": params.get(c) if isinstance(params, dict) else None}
            for c, k in self.keys.items()
        }  # fmt: skip
        return {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.identity["robot_type"],
            "total_episodes": episodes,
            "total_frames": frames,
            "total_tasks": 1,
            "chunks_size": self.chunks_size,
            "data_files_size_in_mb": self.data_mb,
            "video_files_size_in_mb": self.video_mb,
            "fps": src.fps,
            "splits": {"train": f"0:{episodes}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "features": self.features,
            "vil": {
                "cameras": cams,  # each camera's parameters in episode 0 (every episode's: vil/attrs)
                "action_spec": src.spec.get("action"),
                "spec": src.spec,
                "dataset": src.identity,
                "export": self.identity,
            },
        }


def _ordered(stats: dict[str, Any], features: dict[str, Any]) -> dict[str, Any]:
    return {k: stats[k] for k in features if k in stats}


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


class _ParquetFiles:
    """data/chunk-CCC/file-FFF.parquet: episodes appended to the current file, the next one begun once
    it would pass `max_mb` (LeRobot's rule: current size + the mean episode's)."""

    def __init__(self, root: Path, template: str, max_mb: float, chunks_size: int):
        self.root, self.template, self.chunks_size = root, template, chunks_size
        self.max_bytes = max_mb * 1024**2
        self.chunk = self.file = self.episodes = 0
        self.writer = None

    def write(self, table) -> dict[str, int]:
        import pyarrow.parquet as pq

        path = self.root / self.template.format(chunk_index=self.chunk, file_index=self.file)
        if self.writer is not None:
            size = path.stat().st_size
            if size + size / max(self.episodes, 1) >= self.max_bytes:
                self.close()
                self.file += 1
                if self.file == self.chunks_size:
                    self.chunk, self.file = self.chunk + 1, 0
                path = self.root / self.template.format(chunk_index=self.chunk, file_index=self.file)
        if self.writer is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            schema = table.schema.with_metadata({"huggingface": json.dumps(_hf_features(table.schema))})
            self.writer = pq.ParquetWriter(path, schema, compression="snappy", use_dictionary=True)
            self.episodes = 0
        self.writer.write_table(table.replace_schema_metadata(self.writer.schema.metadata))
        self.episodes += 1
        return {"data/chunk_index": self.chunk, "data/file_index": self.file}

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def _hf_features(schema) -> dict[str, Any]:
    """The `datasets` features a data file's schema metadata declares (as LeRobot's files carry)."""
    import pyarrow as pa

    def value(t) -> dict[str, str]:
        return {"dtype": {pa.float32(): "float32", pa.float64(): "float64"}.get(t, str(t)), "_type": "Value"}

    feats = {}
    for fld in schema:
        if pa.types.is_fixed_size_list(fld.type):
            feats[fld.name] = {
                "feature": value(fld.type.value_type),
                "length": fld.type.list_size,
                "_type": "List",
            }
        else:
            feats[fld.name] = value(fld.type)
    return {"info": {"features": feats}}


# ------------------------------------------------------------------------------------------ import
@dataclass
class LeRobotFolder:
    """A LeRobotDataset v3.0 folder's metadata: info.json, the episodes table, the task strings."""

    root: Path
    info: dict[str, Any]
    episodes: list[dict[str, Any]]
    tasks: list[str]

    @classmethod
    def open(cls, root: str | Path) -> LeRobotFolder:

        root = Path(root)
        ipath = root / "meta" / "info.json"
        if not ipath.is_file():
            what = "no such folder" if not root.exists() else "no meta/info.json in it"
            raise FileNotFoundError(
                f"{root}: not a LeRobotDataset folder ({what}); a LeRobotDataset root holds "
                "meta/info.json, meta/episodes/, data/ and videos/ (format.source)"
            )
        info = read_json(
            ipath, "the folder is damaged: fetch or export the LeRobotDataset again (format.source)"
        )
        version = info.get("codebase_version")
        if version != CODEBASE_VERSION:
            raise ValueError(
                f"{root}: LeRobotDataset codebase_version {version!r}; valid versions: [{CODEBASE_VERSION!r}] "
                "(convert older ones with lerobot's datasets/v30/convert_dataset_v21_to_v30.py)"
            )
        files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
        if not files:
            raise FileNotFoundError(f"{root}: no episodes table (meta/episodes/chunk-*/file-*.parquet)")
        episodes = []
        for f in files:  # without the stats columns, which vil does not use
            names = [n for n in read_parquet(f, schema=True).names if not n.startswith("stats/")]
            episodes += read_parquet(f, names).to_pylist()
        episodes.sort(key=lambda e: e["episode_index"])
        tasks = (
            read_parquet(root / "meta" / "tasks.parquet").to_pandas().sort_values("task_index").index.tolist()
        )
        return cls(root, info, episodes, [str(t) for t in tasks])

    @property
    def fps(self) -> int:
        return int(self.info["fps"])

    @property
    def camera_keys(self) -> list[str]:
        return [k for k, f in self.info["features"].items() if f["dtype"] in ("video", "image")]

    def cameras(self, mapping: Mapping[str, str] | None = None) -> dict[str, str]:
        """vil camera -> LeRobot key: `mapping` checked against the folder's camera keys, else every
        observation.images.<name> (and any other camera key, whole) as camera <name>."""
        valid = self.camera_keys
        if mapping:
            for cam, key in mapping.items():
                if key not in valid:
                    raise ValueError(
                        f"unknown LeRobot camera key {key!r} (format.cameras.{cam}); valid keys of "
                        f"{self.root}: {valid}"
                    )
            return {str(c): str(k) for c, k in mapping.items()}
        return {k.removeprefix(IMAGE_PREFIX): k for k in valid}


def import_lerobot(
    source: str | Path,
    out: str | Path,
    *,
    cameras: Mapping[str, str] | None = None,
    egocentric: Sequence[str] = (),
    exocentric: str | None = None,
    codec: str = "gzip",
    progress: bool = True,
) -> dict[str, Any]:
    """Write the LeRobotDataset at `source` as a new vil dataset folder `out` (episode_<i>.hdf5,
    manifest.json, dataset.json); the cameras `egocentric` and `exocentric` must be among those imported.
    Returns a summary (episodes, frames, seconds, the manifest; `done_before` when `out` already held
    this very import)."""
    if codec not in CODECS:
        raise ValueError(f"unknown image codec {codec!r} (format.codec); valid codecs: {list(CODECS)}")
    lr = LeRobotFolder.open(source)
    cams = lr.cameras(cameras)
    needed = [*egocentric, *([exocentric] if exocentric else [])]
    if missing := [c for c in needed if c not in cams]:
        raise ValueError(
            f"the import names its cameras {sorted(cams)} but training needs {missing} (task.egocentric="
            f"{list(egocentric)}, exocentric viewpoint.name={exocentric!r}): map LeRobot keys onto them, e.g. "
            f"format.cameras='{{{', '.join(f'{c}: <key>' for c in needed)}}}'; camera keys of {lr.root}: "
            f"{lr.camera_keys}"
        )
    feats = lr.info["features"]
    if absent := [k for k in (STATE, ACTION) if k not in feats]:
        raise ValueError(f"{lr.root}: no {absent} feature(s); vil needs both; features: {sorted(feats)}")
    out = Path(out)
    identity = {"source": str(lr.root.resolve()), "info": _digest(lr.root / "meta" / "info.json"),
                "cameras": cams, "codec": codec}  # fmt: skip
    if out.exists():
        return _imported_before(out, identity)
    t0 = time.perf_counter()
    with atomic_dir(out) as tmp:
        manifest = _VilWriter(lr, tmp, cams, identity, progress).write()
    return _import_summary(out, manifest, time.perf_counter() - t0, done_before=False)


def _import_summary(out: Path, manifest: dict[str, Any], seconds: float, done_before: bool) -> dict[str, Any]:
    frames = sum(int(e["frames"]) for e in manifest["episodes"])
    return {"out": str(out), "episodes": manifest["num_episodes"], "frames": frames, "seconds": seconds,
            "done_before": done_before, "manifest": manifest}  # fmt: skip


def _digest(path: Path) -> str:
    return hashlib.sha1(path.read_bytes()).hexdigest()[:16]


def _imported_before(out: Path, identity: dict[str, Any]) -> dict[str, Any]:
    try:
        old = read_json(out / "dataset.json").get("lerobot_import")
        manifest = read_json(out / "manifest.json")
    except (OSError, ValueError):
        old = manifest = None
    if old == identity:
        return _import_summary(out, manifest, 0.0, done_before=True)
    raise FileExistsError(
        f"{out} exists and holds another dataset (not this import of {identity['source']} with cameras "
        f"{identity['cameras']}): choose another data.name"
    )


class _VilWriter:
    """Fills an empty folder with the vil episodes of a LeRobot folder."""

    def __init__(self, lr: LeRobotFolder, root: Path, cams: dict[str, str], identity: dict[str, Any],
                 progress: bool):  # fmt: skip
        self.lr, self.root, self.cams, self.identity, self.progress = lr, root, cams, identity, progress
        self.vil = lr.info.get("vil") or {}
        self._data: tuple[tuple[int, int], Any] | None = None

    def write(self) -> dict[str, Any]:
        from tqdm import tqdm

        lr, feats = self.lr, self.lr.info["features"]
        videos = {c: _VideoReader(lr.root, lr.info.get("video_path") or VIDEO_PATH, k, lr.fps)
                  for c, k in self.cams.items() if feats[k]["dtype"] == "video"}  # fmt: skip
        spec = self._action_spec()
        entries = []
        try:
            for ep in tqdm(lr.episodes, desc=f"vil {lr.root.name}", disable=not self.progress, leave=False):
                e, T = int(ep["episode_index"]), int(ep["length"])
                cols = self._rows(ep)
                images = {}
                for cam, key in self.cams.items():
                    if cam in videos:
                        p = f"videos/{key}/"
                        images[cam] = videos[cam].episode(
                            e, ep[p + "chunk_index"], ep[p + "file_index"], float(ep[p + "from_timestamp"]), T
                        )
                    else:
                        images[cam] = _decode_images(cols[key], key, e)
                attrs = self._attrs(ep, e, spec)
                qpos = np.asarray(cols[STATE], np.float64)
                qvel = cols.get(OPTIONAL["qvel"])
                env_state = cols.get(OPTIONAL["env_state"])
                env_state = None if env_state is None else np.asarray(env_state, np.float64)
                reward = cols.get(OPTIONAL["reward"])
                if reward is not None and not np.array_equal(reward, np.round(reward)):
                    log.warning("episode %d: non-integer next.reward not kept (vil's /reward is int8)", e)
                    reward = None
                name = f"episode_{len(entries)}.hdf5"
                write_episode(
                    self.root / name,
                    qpos=qpos,
                    qvel=np.asarray(qvel, np.float64) if qvel is not None else np.zeros_like(qpos),
                    action=np.asarray(cols[ACTION], np.float64),
                    images=images,
                    env_state=env_state,
                    reward=reward,
                    attrs=attrs,
                    codec=self.identity["codec"],
                )
                entries.append({"index": len(entries), "seed": int(attrs.get("seed", e)),
                                "success": attrs.get("success"), "file": name, "frames": T,
                                "lerobot_episode_index": e})  # fmt: skip
        finally:
            for v in videos.values():
                v.close()
        return self._manifest(entries, spec)

    def _rows(self, ep: dict[str, Any]) -> dict[str, np.ndarray]:
        """The episode's frames from its data file, in frame order: feature -> (T, ...) values."""
        import pyarrow as pa
        import pyarrow.compute as pc

        at = (int(ep["data/chunk_index"]), int(ep["data/file_index"]))
        if self._data is None or self._data[0] != at:
            rel = (self.lr.info.get("data_path") or DATA_PATH).format(chunk_index=at[0], file_index=at[1])
            self._data = (at, read_parquet(self.lr.root / rel))
        table = self._data[1]
        e, T = int(ep["episode_index"]), int(ep["length"])
        rows = table.filter(pc.equal(table["episode_index"], e))
        if rows.num_rows != T:
            raise ValueError(
                f"{self.lr.root}: episode {e} has {rows.num_rows} frames in its data file, {T} listed"
            )
        fi = rows["frame_index"].to_numpy()
        if not np.array_equal(fi, np.arange(T)):
            rows = rows.take(np.argsort(fi, kind="stable"))
        out = {}
        for name in rows.column_names:
            col = rows[name].combine_chunks()
            if pa.types.is_struct(col.type):  # an image feature: {bytes, path} per frame
                out[name] = col.to_pylist()
            elif pa.types.is_fixed_size_list(col.type):
                out[name] = col.flatten().to_numpy(zero_copy_only=False).reshape(T, col.type.list_size)
            elif pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
                out[name] = np.stack(col.to_numpy(zero_copy_only=False))
            else:
                out[name] = col.to_numpy(zero_copy_only=False)
        return out

    def _action_spec(self) -> dict[str, Any]:
        if self.vil.get("action_spec"):
            return dict(self.vil["action_spec"])
        return _vector_spec(self.lr.info["features"][ACTION])

    def _attrs(self, ep: dict[str, Any], e: int, spec: dict[str, Any]) -> dict[str, Any]:
        """The episode's attributes: those vil exported (vil/attrs), else what the LeRobot folder states."""
        if ep.get("vil/attrs"):
            attrs = json.loads(ep["vil/attrs"])
            for k in ("complete", "codec", "compress"):
                attrs.pop(k, None)
            return attrs
        params = {c: (self.vil.get("cameras") or {}).get(c, {}).get("params") for c in self.cams}
        return {
            "sim": False,
            "task": (ep.get("tasks") or self.lr.tasks or [""])[0],
            "episode_index": e,
            "seed": e,
            "dt": 1.0 / self.lr.fps,
            "cameras": {c: p for c, p in params.items() if p},
            "spec": {"action": spec, "qpos": _vector_spec(self.lr.info["features"][STATE])},
            "source": "lerobot",
        }

    def _manifest(self, entries: list[dict[str, Any]], spec: dict[str, Any]) -> dict[str, Any]:
        from vil.io import atomic_write_json

        lr = self.lr
        base = dict(self.vil.get("dataset") or {})
        dataset = {**base, "cameras": list(self.cams), "fps": lr.fps, "lerobot_import": self.identity}
        manifest = {
            "task": (lr.tasks or [""])[0],
            "num_episodes": len(entries),
            "source": "lerobot",
            "fps": lr.fps,
            "lerobot": {
                "root": str(lr.root),
                "codebase_version": lr.info["codebase_version"],
                "robot_type": lr.info.get("robot_type"),
                "cameras": self.cams,
            },  # fmt: skip
            "action_spec": spec,
            "episodes": entries,
        }
        atomic_write_json(self.root / "dataset.json", dataset)
        atomic_write_json(self.root / "manifest.json", manifest)
        return manifest


def _vector_spec(feature: Mapping[str, Any]) -> dict[str, Any]:
    """The spec vil declares for a LeRobot vector feature: absolute values, named as LeRobot names them
    (the gripper dimensions are those whose name says gripper)."""
    names = feature.get("names")
    names = names if isinstance(names, list) and all(isinstance(n, str) for n in names) else None
    spec: dict[str, Any] = {"kind": "lerobot", "dim": int(feature["shape"][0]), "frame": "absolute"}
    if names:
        spec["names"] = names
        if grip := [i for i, n in enumerate(names) if "gripper" in n.lower()]:
            spec["gripper_indices"] = grip
    return spec


def _decode_images(values: list, key: str, e: int) -> np.ndarray:
    """An `image` feature's frames (PNG/JPEG bytes in the data file) as (T, H, W, 3) uint8."""
    import cv2

    out = []
    for t, v in enumerate(values):
        raw = np.frombuffer((v or {}).get("bytes") or b"", np.uint8)
        im = cv2.imdecode(raw, cv2.IMREAD_COLOR) if raw.size else None
        if im is None:
            raise ValueError(f"episode {e}: frame {t} of {key} holds no decodable image bytes")
        out.append(im[..., ::-1])
    return np.stack(out)
