"""Episode files in ACT's HDF5 layout, written atomically, read with fast random frame access.
An episode holds `/observations/qpos` (T, P), `/observations/qvel` (T, P), `/observations/env_state` (T,
S), `/observations/images/<cam>` (T, H, W, 3) uint8 chunked one frame per chunk, `/action` (T, A) and
`/reward` (T,) int8, with the attributes sim=True, task, seed, success, max_reward, codec, cameras
(JSON), spec (JSON) and complete, so ACT's readers work unchanged with the default codec. Codecs: `gzip`
(lossless, default: frames stay plain uint8 arrays to any HDF5 reader), `lzf` (lossless, faster, an
h5py-only filter) and `jpeg` (act-plus-plus' `compress` layout: padded JPEG bytes per frame plus
`/compress_len`, attribute `quality`). User guide: docs/architecture.md (Faithfulness to ACT and
gym-aloha)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vil.core.errors import UserError

__all__ = ["EpisodeError", "NonFiniteError", "EpisodeReader", "write_episode", "CODECS", "is_complete"]

CODECS = ("gzip", "lzf", "jpeg")


class EpisodeError(UserError, RuntimeError):
    """An episode file that is missing, truncated, corrupt or incomplete (an expected error: vil.core.errors)."""


# what to do about an episode file that cannot be read
RERECORD = "delete it and record it again (python -m vil.collect records the episodes a dataset lacks)"


class NonFiniteError(EpisodeError):
    """An episode whose numeric arrays (/action, /observations/qpos, /observations/qvel) hold NaN or Inf."""

    def __init__(self, message: str, path: Path, field: str, index: tuple[int, ...], count: int):
        super().__init__(message)
        self.path, self.field, self.index, self.count = path, field, index, count


def _json(obj: Any) -> str:
    return json.dumps(obj, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o))


def write_episode(
    path: str | Path,
    *,
    qpos: np.ndarray,
    qvel: np.ndarray,
    action: np.ndarray,
    images: Mapping[str, np.ndarray],
    attrs: Mapping[str, Any],
    env_state: np.ndarray | None = None,
    reward: np.ndarray | None = None,
    codec: str = "gzip",
    jpeg_quality: int = 95,
) -> Path:
    """Write one episode atomically: a `.partial` file renamed onto `path` once closed."""
    if codec not in CODECS:
        raise ValueError(f"unknown image codec {codec!r}; valid codecs: {list(CODECS)}")
    path = Path(path)
    T = len(action)
    for name, arr in (("qpos", qpos), ("qvel", qvel)):
        if len(arr) != T:
            raise ValueError(f"{name} has {len(arr)} steps but action has {T}")
    for cam, im in images.items():
        if im.shape[0] != T or im.ndim != 4 or im.shape[-1] != 3 or im.dtype != np.uint8:
            raise ValueError(f"images[{cam!r}] must be (T={T}, H, W, 3) uint8, got {im.shape} {im.dtype}")
    tmp = path.with_name(path.name + f".partial-{os.getpid()}")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["sim"] = bool(attrs.get("sim", True))
            for k, v in attrs.items():
                f.attrs[k] = (
                    v if isinstance(v, (int, float, str, bool, np.integer, np.floating)) else _json(v)
                )
            f.attrs["codec"] = codec
            f.attrs["compress"] = codec == "jpeg"
            obs = f.create_group("observations")
            ck = {"fletcher32": True}  # per-chunk checksums: corruption is detected on read
            obs.create_dataset("qpos", data=np.asarray(qpos, np.float64), **ck)
            obs.create_dataset("qvel", data=np.asarray(qvel, np.float64), **ck)
            if env_state is not None:
                obs.create_dataset("env_state", data=np.asarray(env_state, np.float64), **ck)
            f.create_dataset("action", data=np.asarray(action, np.float64), **ck)
            if reward is not None:
                f.create_dataset("reward", data=np.asarray(reward, np.int8), **ck)
            ig = obs.create_group("images")
            for cam, im in images.items():
                _write_images(f, ig, cam, im, codec, jpeg_quality)
            f.attrs["complete"] = True
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _write_images(
    f: h5py.File, group: h5py.Group, cam: str, im: np.ndarray, codec: str, quality: int
) -> None:
    T, H, W, _ = im.shape
    if codec == "jpeg":
        import cv2

        enc = [
            cv2.imencode(".jpg", fr[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])[1].ravel() for fr in im
        ]
        lens = np.array([len(e) for e in enc], np.int64)
        buf = np.zeros((T, int(lens.max())), np.uint8)
        for i, e in enumerate(enc):
            buf[i, : len(e)] = e
        ds = group.create_dataset(cam, data=buf, chunks=(1, buf.shape[1]), fletcher32=True)
        ds.attrs["shape"] = (H, W, 3)
        ds.attrs["quality"] = quality
        cl = f.require_group("compress_len")
        cl.create_dataset(cam, data=lens)
    else:
        kw = {"compression": "gzip", "compression_opts": 4} if codec == "gzip" else {"compression": "lzf"}
        group.create_dataset(cam, data=im, chunks=(1, H, W, 3), fletcher32=True, **kw)


def cv2_error() -> type[Exception]:
    try:
        import cv2

        return cv2.error
    except ImportError:  # pragma: no cover
        return OSError


REQUIRED = ("observations/qpos", "observations/qvel", "action")
FINITE = ("action", "observations/qpos", "observations/qvel")  # what training reads: must be finite


def is_complete(path: str | Path) -> bool:
    """True if `path` is a finished, readable episode file (used to resume collection)."""
    try:
        EpisodeReader(path).close()
        return True
    except EpisodeError:
        return False


@dataclass
class _Images:
    ds: h5py.Dataset
    lens: np.ndarray | None
    shape: tuple[int, int, int]
    path: Path

    def __len__(self) -> int:
        return self.ds.shape[0]

    def __getitem__(self, t: int) -> np.ndarray:
        try:
            if self.lens is None:
                return self.ds[t]
            import cv2

            raw = self.ds[t][: self.lens[t]]
            return cv2.imdecode(raw, cv2.IMREAD_COLOR)[..., ::-1].copy()
        except (OSError, cv2_error()) as e:
            raise EpisodeError(
                f"{self.path}: frame {t} of {self.ds.name} is corrupt ({e}), {RERECORD}"
            ) from e

    def all(self) -> np.ndarray:
        if self.lens is None:
            return self.ds[()]
        return np.stack([self[t] for t in range(len(self))])


class EpisodeReader:
    """Open an episode file; `images(cam)[t]` decodes one frame without reading the others.

    `verify="fast"` checks the structure, the numeric arrays and each camera's last frame (what an
    interrupted writer could leave wrong); `verify="full"` also reads every frame, so any corrupt
    chunk is found by its checksum. Every frame read is checksum-verified either way.
    """

    def __init__(self, path: str | Path, verify: str = "fast"):
        if verify not in ("fast", "full"):
            raise ValueError(f"unknown verify mode {verify!r}; valid: ['fast', 'full']")
        self.verify = verify
        self.path = Path(path)
        if not self.path.is_file():
            raise EpisodeError(f"{self.path}: no such episode file, record it (python -m vil.collect)")
        try:
            self.f = h5py.File(self.path, "r")
        except OSError as e:
            raise EpisodeError(
                f"{self.path}: not a readable HDF5 file (truncated or corrupt: {e}), {RERECORD}"
            ) from e
        try:
            self._validate()
        except EpisodeError:
            self.f.close()
            raise

    def _validate(self) -> None:
        f, p = self.f, self.path
        if not f.attrs.get("complete", False):
            raise EpisodeError(
                f"{p}: incomplete episode (no 'complete' flag; the writer was interrupted), {RERECORD}"
            )
        for k in REQUIRED:
            if k not in f:
                raise EpisodeError(f"{p}: missing dataset /{k}, {RERECORD}")
        try:
            T = f["action"].shape[0]
            for k in ("observations/qpos", "observations/qvel"):
                if f[k].shape[0] != T:
                    raise EpisodeError(f"{p}: /{k} has {f[k].shape[0]} steps, /action has {T}, {RERECORD}")
            for cam in self.cameras:
                n = f["observations/images"][cam].shape[0]
                if n != T:
                    raise EpisodeError(f"{p}: images/{cam} has {n} frames, /action has {T}, {RERECORD}")
            # read the numeric arrays and the last frame of each camera: catches truncated chunks
            for k in ("action", "observations/qpos", "observations/qvel"):
                f[k][()]
            for cam in self.cameras:
                ims = self.images(cam)
                for t in range(T) if self.verify == "full" else (T - 1,):
                    ims[t]
        except EpisodeError:
            raise
        except Exception as e:  # h5py raises OSError/KeyError/ValueError on damaged data
            raise EpisodeError(f"{p}: corrupt data ({type(e).__name__}: {e}), {RERECORD}") from e

    def check_finite(self) -> None:
        """Raise NonFiniteError naming the file, the field and the first bad (step, dim) if /action,
        /observations/qpos or /observations/qvel hold a NaN or an infinity."""
        for k in FINITE:
            a = np.asarray(self.f[k][()])
            bad = ~np.isfinite(a)
            if bad.any():
                first = tuple(int(i) for i in np.argwhere(bad)[0])
                at = "[" + ", ".join(map(str, first)) + "]"
                raise NonFiniteError(
                    f"{self.path}: /{k} holds {int(bad.sum())} non-finite value(s) (NaN/Inf); the first is "
                    f"/{k}{at} = {a[first]} (step {first[0]} of {len(a)}). Re-record the episode, or set "
                    "loader.skip_bad_episodes=true to train without it",
                    self.path,
                    f"/{k}",
                    first,
                    int(bad.sum()),
                )

    # -- metadata
    @property
    def attrs(self) -> dict[str, Any]:
        out = {}
        for k, v in self.f.attrs.items():
            if isinstance(v, str) and v[:1] in "[{":
                try:
                    v = json.loads(v)
                except json.JSONDecodeError:
                    pass
            out[k] = v.item() if isinstance(v, np.generic) else v
        return out

    @property
    def cameras(self) -> list[str]:
        return list(self.f["observations/images"].keys()) if "observations/images" in self.f else []

    def __len__(self) -> int:
        return self.f["action"].shape[0]

    # -- arrays
    @property
    def qpos(self) -> np.ndarray:
        return self.f["observations/qpos"][()]

    @property
    def qvel(self) -> np.ndarray:
        return self.f["observations/qvel"][()]

    @property
    def action(self) -> np.ndarray:
        return self.f["action"][()]

    @property
    def reward(self) -> np.ndarray | None:
        return self.f["reward"][()] if "reward" in self.f else None

    @property
    def env_state(self) -> np.ndarray | None:
        return self.f["observations/env_state"][()] if "observations/env_state" in self.f else None

    def images(self, cam: str) -> _Images:
        if cam not in self.cameras:
            raise KeyError(f"{self.path}: no camera {cam!r}; recorded cameras: {self.cameras}")
        ds = self.f["observations/images"][cam]
        if self.f.attrs.get("compress", False):
            return _Images(ds, self.f["compress_len"][cam][()], tuple(ds.attrs["shape"]), self.path)
        return _Images(ds, None, tuple(ds.shape[1:]), self.path)

    def close(self) -> None:
        self.f.close()

    def __enter__(self) -> EpisodeReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
