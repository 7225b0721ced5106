"""A LeRobotDataset v3.0 folder read: its metadata (`LeRobotFolder`: info.json, the episodes table, the
task strings) and its episodes written as a new vil dataset folder (`import_lerobot`, `python -m
vil.export format=vil`: episode_<i>.hdf5, manifest.json, dataset.json), each video decoded once, in
order. The folder is written atomically (vil.core.io.atomic_dir) and an import is idempotent: a rerun with
the same source, cameras and codec finds the folder done; a folder holding anything else is refused."""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vil.core.io import atomic_dir, read_json, read_parquet
from vil.data.episode import CODECS, write_episode
from vil.data.lerobot.schema import (
    ACTION,
    CODEBASE_VERSION,
    DATA_PATH,
    IMAGE_PREFIX,
    OPTIONAL,
    STATE,
    VIDEO_PATH,
)
from vil.data.lerobot.video import VideoReader

__all__ = ["LeRobotFolder", "import_lerobot"]

log = logging.getLogger(__name__)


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
        videos = {c: VideoReader(lr.root, lr.info.get("video_path") or VIDEO_PATH, k, lr.fps)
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
        from vil.core.io import atomic_write_json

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
