"""A vil dataset written as a LeRobotDataset v3.0 folder (`export_lerobot`, `python -m vil.export
format=lerobot`): parquet data files, one mp4 stream per camera, the episodes table, exact statistics,
and what LeRobot has no field for carried along unread (info.json's "vil" block: each camera's key, role
and parameters, the action spec, the source's identity; the episodes table's `vil/attrs` column: each
episode's attributes). The folder is written atomically (vil.core.io.atomic_dir) and an export is idempotent:
a rerun with the same inputs and settings finds the folder done; other settings are refused rather than
mixed into it."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vil.core.io import atomic_dir, read_json
from vil.data.dataset import file_id, load_dataset_info
from vil.data.episode import EpisodeReader
from vil.data.lerobot.dataset_stats import histogram, image_stats, vector_stats
from vil.data.lerobot.schema import (
    ACTION,
    CODEBASE_VERSION,
    DATA_PATH,
    EPISODES_PATH,
    FRAME_FEATURES,
    OPTIONAL,
    STATE,
    VIDEO_PATH,
    camera_key,
)
from vil.data.lerobot.video import VideoSpec, VideoWriter, video_info

__all__ = ["DTYPES", "EXPORT_VERSION", "export_lerobot"]

log = logging.getLogger(__name__)

DTYPES = ("float32", "float64")
EXPORT_VERSION = 1  # of what vil writes into a LeRobot folder (the "vil" block's layout)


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
        "source": {"dataset": src.identity, "episodes": [file_id(p) for p in src.episodes]},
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
        videos = {c: VideoWriter(self.root, k, fps, self.spec, self.video_mb, self.chunks_size)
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
                    stats = {k: vector_stats(v) for k, v in frame_cols.items()}
                    for cam, key in self.keys.items():
                        frames = r.images(cam).all()
                        shapes[cam] = frames.shape[1:]
                        row.update(videos[cam].write_episode(frames))
                        h = histogram(frames)
                        hists[cam] += h
                        stats[key] = image_stats(h, T)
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
        stats = {k: vector_stats(np.concatenate(v)) for k, v in columns.items()}
        stats.update({self.keys[c]: image_stats(h, total) for c, h in hists.items()})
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
                      "info": video_info(first)}  # fmt: skip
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
