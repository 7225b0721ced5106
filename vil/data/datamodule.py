"""Training data: episodes streamed from disk, batches gathered by index, frozen-feature cache.

A sample is (inputs of the configured cameras at t, qpos at t, actions t..t+K with a pad mask).
Splits are by episode (80/20, seeded). Camera slots are the policy's camera names; each slot reads
a source camera of the dataset (the same name by default; `val_exocentric` lets validation read
another view, the authors' leaky protocol, opt-in only).

Memory is bounded by design: qpos / actions (small) are held in RAM, frames are not. A live-image
slot reads its frames from a frame cache beside the data, `<dataset>/frames/<camera>-<H>x<W>-<digest>.npy`
(every frame of the camera, all episodes in order, uint8 (N, H, W, 3) as recorded), written once from
the episode files; a frozen-trunk slot reads the feature cache. Rows are read per batch with positional reads
(`os.preadv`), not mapped: what a batch needs is read into the batch and nothing else stays resident
(file pages live in the kernel's page cache, shared by every process, not in any process's RSS).
`frame_source="episodes"` reads live frames straight from the episode files instead (no copy on
disk; one HDF5 chunk, i.e. one frame, decompressed per read).
Batches are gathered in DataLoader worker processes (`num_workers`); the sampler draws every batch's
(episode, t, view) indices in the main process, so batches are the same whatever the worker count.

Frozen-feature path: a slot whose backbone trunk is frozen (and no augmentation) is served from a
cache of trunk features computed once per (dataset, camera, backbone, weights, init_seed, image size)
and stored in `<dataset>/features/`; any change of those inputs changes the cache key. The cache is
computed on the training device (`device`), in batches. Building a cache (features or frames) holds
an exclusive lock on `<cache>.lock`, so cells of a parallel sweep (Hydra's joblib launcher, several
SLURM jobs on one file system) that need the same cache wait for the first builder and load its file
instead of computing it again. Caches are written to a temporary file, block by block, and renamed
into place once complete.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, Sampler

from vil.data.dataset import DatasetInfo, load_dataset_info, split_episodes
from vil.data.episode import EpisodeError, EpisodeReader, NonFiniteError
from vil.data.normalizer import Normalizer
from vil.io import atomic_write_json
from vil.models.backbones import Backbone
from vil.models.encoder import FeatureStats
from vil.models.plucker import pose_key
from vil.runtime import default_device, module_device

__all__ = ["DatasetInfo", "EpisodeDataModule", "feature_cache", "frame_cache", "load_dataset_info"]

CACHE_VERSION = 1
FRAME_CACHE_VERSION = 1
FRAME_SOURCES = ("cache", "episodes")


# --------------------------------------------------------------------------------- feature cache
def _weights_id(weights: str | None) -> str:
    if not weights:
        return "random"
    p = Path(weights)
    if p.is_file():
        st = p.stat()
        return f"{p.name}:{st.st_size}:{int(st.st_mtime)}"
    return str(weights)


def cache_key(info: DatasetInfo, cam: str, bb: Backbone, hw: tuple[int, int]) -> dict[str, Any]:
    return {
        "version": CACHE_VERSION,
        "dataset": info.identity,
        "episodes": len(info.episodes),
        "camera": cam,
        "backbone": bb.name,
        "weights": _weights_id(bb.weights),
        "init_seed": bb.init_seed,
        "image_hw": list(hw),
        **({"crop": list(bb.crop)} if bb.crop else {}),  # absent when uncropped: old caches stay valid
    }


@contextlib.contextmanager
def build_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive advisory lock on `path` (created if absent) for the block: processes that
    build the same file take turns. No-op where `fcntl` is missing (Windows); the caller's atomic
    rename still keeps the file whole there, at the cost of duplicated work."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def feature_cache_path(info: DatasetInfo, cam: str, bb: Backbone) -> tuple[Path, dict[str, Any]]:
    """Where `feature_cache` keeps the features of (`info`, `cam`, `bb`), and the key it names."""
    with EpisodeReader(info.episodes[0]) as r:
        hw = tuple(r.images(cam).shape[:2])
    key = cache_key(info, cam, bb, hw)
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return info.root / "features" / f"{cam}-{bb.name}-s{bb.init_seed}-{hw[0]}x{hw[1]}-{digest}.npy", key


@contextlib.contextmanager
def _on_device(m: torch.nn.Module, device: torch.device) -> Iterator[None]:
    """Run the block with `m` on `device`, then put it back where it was."""
    before = module_device(m)
    m.to(device)
    try:
        yield
    finally:
        m.to(before)


class _NpyWriter:
    """A C-order .npy file written block by block (only the block in RAM) to a temporary file, renamed
    onto `path` by `commit` once every row is written; `abort` removes the temporary file.

    `tmp` names the temporary file (default: one per process). `resume_rows` reopens an existing
    temporary file and goes on after its first `resume_rows` rows (what a killed build had made sure
    of with `sync`); rows after them are cut off."""

    def __init__(
        self,
        path: Path,
        shape: tuple[int, ...],
        dtype: np.dtype,
        tmp: Path | None = None,
        resume_rows: int = 0,
    ):
        self.path, self.shape, self.dtype, self.rows = path, tuple(int(n) for n in shape), np.dtype(dtype), 0
        self.tmp = tmp or path.with_name(path.name + f".partial-{os.getpid()}.npy")
        header = {
            "descr": np.lib.format.dtype_to_descr(self.dtype),
            "fortran_order": False,
            "shape": self.shape,
        }
        if resume_rows:
            self.fh = open(self.tmp, "r+b")
            np.lib.format.read_magic(self.fh)
            got = np.lib.format.read_array_header_1_0(self.fh)
            if got != (self.shape, False, self.dtype):
                self.fh.close()
                raise ValueError(f"{self.tmp.name}: header {got}, expected {(self.shape, False, self.dtype)}")
            end = self.fh.tell() + resume_rows * self.row_bytes
            if os.fstat(self.fh.fileno()).st_size < end:
                self.fh.close()
                raise ValueError(f"{self.tmp.name}: shorter than the {resume_rows} rows it is said to hold")
            self.fh.seek(end)
            self.fh.truncate()
            self.rows = resume_rows
        else:
            self.fh = open(self.tmp, "wb")
            np.lib.format.write_array_header_1_0(self.fh, header)

    @property
    def row_bytes(self) -> int:
        return int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize

    def sync(self) -> None:
        """Every row written so far is on disk (a resumed build may count on them)."""
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def write(self, block: np.ndarray) -> None:
        if block.shape[1:] != self.shape[1:] or block.dtype != self.dtype:
            raise ValueError(
                f"{self.path.name}: block {block.shape} {block.dtype}, file rows {self.shape[1:]}"
            )
        np.ascontiguousarray(block).tofile(self.fh)
        self.rows += len(block)

    def commit(self) -> None:
        self.fh.close()
        if self.rows != self.shape[0]:
            self.abort()
            raise RuntimeError(f"{self.path.name}: wrote {self.rows} rows of {self.shape[0]}")
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self.fh.close()
        self.tmp.unlink(missing_ok=True)

    def close(self) -> None:
        """Stop writing and keep the temporary file (what a resumed build goes on from)."""
        self.fh.close()


def _read_frames(ims, i: int, j: int) -> np.ndarray:
    """Frames i..j-1 (uint8 (n, H, W, 3)) of one camera of an open episode."""
    if ims.lens is not None:  # JPEG: decoded one by one
        return np.stack([ims[t] for t in range(i, j)])
    try:
        return ims.ds[i:j]
    except OSError as e:
        raise EpisodeError(f"{ims.path}: frames {i}..{j - 1} of {ims.ds.name} are corrupt ({e})") from e


@torch.no_grad()
def feature_cache(
    info: DatasetInfo,
    cam: str,
    bb: Backbone,
    batch: int = 64,
    progress: bool = True,
    device: torch.device | str | None = None,
) -> np.ndarray:
    """Trunk features of every frame of `cam` (all episodes, in order) as a read-only fp16 memmap.

    Built (once) on `device` (default: CUDA if available, else the CPU), `batch` frames at a time; the
    backbone is moved there for the build and back afterwards."""
    path, key = feature_cache_path(info, cam, bb)
    path.parent.mkdir(exist_ok=True)
    if path.exists():
        return np.load(path, mmap_mode="r")
    with build_lock(path.with_suffix(".lock")):
        if path.exists():  # another process built it while this one waited
            return np.load(path, mmap_mode="r")
        dev = torch.device(device) if device is not None else default_device()
        return _build_feature_cache(info, cam, bb, key, path, batch, progress, dev)


def _build_feature_cache(
    info: DatasetInfo,
    cam: str,
    bb: Backbone,
    key: dict[str, Any],
    path: Path,
    batch: int,
    progress: bool,
    device: torch.device | None = None,
) -> np.ndarray:
    from tqdm import tqdm

    device = device or torch.device("cpu")
    total = sum(_episode_lengths(info))
    tmp, progress_file = (
        path.with_name(path.name + ".partial.npy"),
        path.with_name(path.name + ".partial.json"),
    )
    for stale in path.parent.glob(path.name + ".partial-*"):  # per-process files of older builds
        stale.unlink(missing_ok=True)  # (under the build lock: no builder of this file is alive)
    done, writer = _resumable(progress_file, tmp, key, total, batch), None
    if done:
        try:
            writer = _NpyWriter(path, (total, *done["row_shape"]), np.float16, tmp, resume_rows=done["rows"])
        except ValueError:  # a temporary file that does not hold what its record says: start over
            done = None
    start = done["episodes"] if done else 0
    was_training = bb.training
    try:
        with _on_device(bb, device):
            bb.eval()
            eps = tqdm(total=len(info.episodes), initial=start, desc=f"features {cam}/{bb.name}",
                       disable=not progress, leave=False)  # fmt: skip
            for k, ep in enumerate(info.episodes[start:], start):
                with EpisodeReader(ep) as r:
                    ims = r.images(cam)
                    for i in range(0, len(ims), batch):  # batches within an episode, as always
                        frames = _read_frames(ims, i, min(i + batch, len(ims)))
                        x = torch.from_numpy(frames).to(device).permute(0, 3, 1, 2).float().div_(255)
                        f = bb.trunk_forward(x).to(torch.float16).cpu().numpy()
                        if writer is None:
                            writer = _NpyWriter(path, (total, *f.shape[1:]), np.float16, tmp)
                        writer.write(f)
                if writer is not None:  # a killed build goes on from the next episode
                    writer.sync()
                    row_shape = list(writer.shape[1:])
                    atomic_write_json(progress_file, dict(key=key, total=total, batch=batch, episodes=k + 1,
                                                          rows=writer.rows, row_shape=row_shape))  # fmt: skip
                eps.update()
            eps.close()
        if writer is None:
            raise ValueError(f"{info.root}: camera {cam!r} has no frames")
        writer.commit()
    except Exception:
        if writer is not None:  # a failed build (not a killed one) starts over
            writer.abort()
        progress_file.unlink(missing_ok=True)
        raise
    except BaseException:  # killed (Ctrl-C, SystemExit): the synced episodes stay for the next build,
        if writer is not None:  # and no handle left open writes into the file a resumed build uses
            writer.close()
        raise
    finally:
        bb.train(was_training)
    path.with_suffix(".json").write_text(json.dumps(key, indent=1))
    progress_file.unlink(missing_ok=True)
    return np.load(path, mmap_mode="r")


def _resumable(progress_file: Path, tmp: Path, key: dict, total: int, batch: int) -> dict[str, Any] | None:
    """The progress record an interrupted build of this very cache left (same key, frame count and
    batch, so the remaining batches are the ones an uninterrupted build computes), None to start over.
    Whether its temporary file holds the rows it records is `_NpyWriter`'s check on reopening it."""
    try:
        done = json.loads(progress_file.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    want = {"key": json.loads(json.dumps(key)), "total": total, "batch": batch}
    return done if tmp.exists() and all(done.get(k) == v for k, v in want.items()) else None


# ---------------------------------------------------------------------------------- frame cache
def _file_id(p: Path) -> list:
    st = p.stat()
    return [p.name, st.st_size, int(st.st_mtime)]


def frame_cache_path(info: DatasetInfo, cam: str) -> tuple[Path, dict[str, Any]]:
    """Where `frame_cache` keeps the uint8 frames of `cam`, and the key it names (the episode files by
    name, size and modification time: re-recorded episodes make a new cache)."""
    with EpisodeReader(info.episodes[0]) as r:
        hw = tuple(r.images(cam).shape[:2])
    key = {
        "version": FRAME_CACHE_VERSION,
        "kind": "frames uint8 (N, H, W, 3)",
        "dataset": info.identity,
        "camera": cam,
        "image_hw": list(hw),
        "episodes": [_file_id(p) for p in info.episodes],
    }
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return info.root / "frames" / f"{cam}-{hw[0]}x{hw[1]}-{digest}.npy", key


def frame_cache(info: DatasetInfo, cam: str, progress: bool = True, block: int = 64) -> Path:
    """Path of the frame cache of `cam`: every frame (all episodes, in order) as a uint8 (N, H, W, 3)
    .npy file, built once from the episode files (`block` frames in RAM at a time), under the same
    lock and atomic rename as the feature cache."""
    path, key = frame_cache_path(info, cam)
    if path.exists():
        return path
    path.parent.mkdir(exist_ok=True)
    with build_lock(path.with_suffix(".lock")):
        if path.exists():  # another process built it while this one waited
            return path
        _build_frame_cache(info, cam, key, path, progress, block)
    return path


def _build_frame_cache(
    info: DatasetInfo, cam: str, key: dict[str, Any], path: Path, progress: bool, block: int
) -> None:
    from tqdm import tqdm

    total = sum(_episode_lengths(info))
    H, W = key["image_hw"]
    writer = _NpyWriter(path, (total, H, W, 3), np.uint8)
    try:
        for ep in tqdm(info.episodes, desc=f"frames {cam}", disable=not progress, leave=False):
            with EpisodeReader(ep) as r:
                ims = r.images(cam)
                if tuple(ims.shape) != (H, W, 3):
                    raise ValueError(f"{ep}: camera {cam!r} frames are {ims.shape}, episode 0's {(H, W, 3)}")
                for i in range(0, len(ims), block):
                    writer.write(_read_frames(ims, i, min(i + block, len(ims))))
        writer.commit()
    except BaseException:
        writer.abort()
        raise
    path.with_suffix(".json").write_text(json.dumps(key, indent=1))


class RowReader:
    """Rows of an array (all frames or features of one camera) read by index into a fresh array.

    A whole C-order .npy file (a path, or a memmap of one as `np.load(..., mmap_mode="r")` gives) is
    read with positional reads, nothing mapped: a process holds only the rows it asked for. It pickles
    as its path (DataLoader workers reopen the file). Any other array is indexed in RAM."""

    def __init__(self, source: str | Path | np.ndarray):
        self.path: Path | None = None
        self.array: np.ndarray | None = None
        if isinstance(source, np.memmap) and getattr(source, "filename", None):
            whole = np.load(source.filename, mmap_mode="r")
            if whole.shape == source.shape and whole.dtype == source.dtype and source.flags.c_contiguous:
                source = Path(source.filename)
        if isinstance(source, (str, Path)):
            m = np.load(source, mmap_mode="r")
            if not m.flags.c_contiguous:
                raise ValueError(f"{source}: not a C-order array")
            self.path, self.offset = Path(source), int(m.offset)
            self.shape, self.dtype = tuple(m.shape), m.dtype
            del m
        else:
            self.array = np.asarray(source)
            self.shape, self.dtype = tuple(self.array.shape), self.array.dtype
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        self._fd: int | None = None
        self._pid = -1

    def __len__(self) -> int:
        return self.shape[0]

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_fd": None, "_pid": -1}

    def __del__(self) -> None:
        try:
            if self._fd is not None and self._pid == os.getpid():
                os.close(self._fd)
        except Exception:  # interpreter shutdown, or a half-built reader
            pass

    def _file(self) -> int:
        if self._fd is None or self._pid != os.getpid():  # a forked worker opens its own
            self._fd, self._pid = os.open(self.path, os.O_RDONLY), os.getpid()
        return self._fd

    def take(self, rows: np.ndarray) -> np.ndarray:
        """Rows `rows` (int array) as a new C-order array (len(rows), *row shape)."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        if len(rows) and (rows.min() < 0 or rows.max() >= self.shape[0]):
            raise IndexError(f"rows out of range [0, {self.shape[0]})")
        if self.array is not None:
            return np.ascontiguousarray(self.array[rows])
        out = np.empty((len(rows), *self.shape[1:]), self.dtype)
        if not hasattr(os, "preadv"):  # pragma: no cover - not POSIX
            out[:] = np.load(self.path, mmap_mode="r")[rows]
            return out
        buf = memoryview(out.reshape(-1).view(np.uint8))
        fd, rb, i = self._file(), self.row_bytes, 0
        while i < len(rows):  # one read per run of consecutive rows
            j = i + 1
            while j < len(rows) and rows[j] == rows[j - 1] + 1:
                j += 1
            view, off = buf[i * rb : j * rb], self.offset + int(rows[i]) * rb
            while len(view):
                n = os.preadv(fd, [view], off)
                if n <= 0:
                    raise EOFError(f"{self.path}: short read at byte {off}")
                view, off = view[n:], off + n
            i = j
        return out


class EpisodeRows:
    """Frames of one camera read straight from the episode files, no frame cache on disk (`frame_source=
    "episodes"`): dataset row r is step t of the episode holding it, one HDF5 chunk (one frame) read and
    decompressed per row. Same interface as `RowReader`; each process opens the files it reads itself
    (HDF5 handles are not shared across fork) and it pickles without them."""

    def __init__(self, info: DatasetInfo, cam: str):
        self.paths, self.cam = list(info.episodes), cam
        lens = _episode_lengths(info)
        self.starts = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
        with EpisodeReader(self.paths[0]) as r:
            H, W, C = r.images(cam).shape
        self.shape, self.dtype = (int(self.starts[-1]), H, W, C), np.dtype(np.uint8)
        self._open: dict[int, Any] = {}
        self._pid = -1

    def __len__(self) -> int:
        return self.shape[0]

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_open": {}, "_pid": -1}

    def _images(self, e: int):
        if self._pid != os.getpid():  # a forked worker opens its own files
            self._open, self._pid = {}, os.getpid()
        if e not in self._open:
            r = EpisodeReader(self.paths[e])
            self._open[e] = (r, r.images(self.cam))
            if tuple(self._open[e][1].shape) != self.shape[1:]:
                raise ValueError(f"{self.paths[e]}: camera {self.cam!r} frames are not {self.shape[1:]}")
        return self._open[e][1]

    def take(self, rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows, np.int64).reshape(-1)
        if len(rows) and (rows.min() < 0 or rows.max() >= self.shape[0]):
            raise IndexError(f"rows out of range [0, {self.shape[0]})")
        out = np.empty((len(rows), *self.shape[1:]), self.dtype)
        eps = np.searchsorted(self.starts, rows, side="right") - 1
        for i, (e, r) in enumerate(zip(eps.tolist(), rows.tolist(), strict=True)):
            out[i] = self._images(e)[r - int(self.starts[e])]
        return out


class SlotFrames:
    """A slot's frames or trunk features over a store's frames, read on demand.

    Indexes like the tensors the store once held: (N, ...) for one camera; (V, N, ...) for a multi-view
    slot, where `[v]` reads (materialises) all of view v and `[views, flat]` reads per sample. Frames
    (`images`: rows (H, W, 3) on disk) come as uint8 (n, 3, H, W) views of (n, H, W, 3) arrays, the
    channels-last strides the in-RAM store served (convolutions see the same memory format)."""

    def __init__(self, views: Sequence[RowReader | EpisodeRows], rows: np.ndarray, images: bool = False):
        self.views, self.rows, self.images = list(views), rows, images  # rows: store frame -> file row
        self.row_shape = self.views[0].shape[1:]

    @property
    def shape(self) -> tuple[int, ...]:
        r = self.row_shape
        n = (len(self.rows), *((r[2], r[0], r[1]) if self.images else r))
        return n if len(self.views) == 1 else (len(self.views), *n)

    def __len__(self) -> int:
        return self.shape[0]

    def read(self, flat: Tensor | np.ndarray, view: Tensor | np.ndarray | None = None) -> Tensor:
        """Frames `flat` (store frame indices) of view `view` per sample (default: view 0)."""
        flat = np.asarray(flat, np.int64).reshape(-1)
        rows = self.rows[flat]
        if view is None or len(self.views) == 1:
            out = self.views[0].take(rows)
        else:
            view = np.asarray(view, np.int64).reshape(-1)
            out = np.empty((len(rows), *self.row_shape), self.views[0].dtype)
            for v in np.unique(view):
                m = view == v
                out[m] = self.views[int(v)].take(rows[m])
        x = torch.from_numpy(out)
        return x.permute(0, 3, 1, 2) if self.images else x

    def __getitem__(self, key) -> Tensor:
        n = len(self.rows)
        if len(self.views) > 1:
            if isinstance(key, tuple):
                view, flat = key
                return self.read(flat, view)
            return self.read(np.arange(n), np.full(n, int(key)))
        if isinstance(key, (int, np.integer)):
            return self.read(np.array([np.arange(n)[key]]))[0]
        if isinstance(key, slice):
            return self.read(np.arange(n)[key])
        return self.read(key)


# ------------------------------------------------------------------------------------ the store
def _slot_kinds(cams: Mapping[str, list[str]], features: Mapping[str, np.ndarray] | None) -> dict[str, str]:
    """Per slot: "trunk" (every camera of it has cached features) or "image" (none has)."""
    kinds = {}
    for s, cs in cams.items():
        cached = {features is not None and c in features for c in cs}
        if len(cached) > 1:
            raise ValueError(f"slot {s!r}: cameras {cs} mix cached features and raw images")
        kinds[s] = "trunk" if cached.pop() else "image"
    return kinds


def _camera_readers(
    info, cams, features, frame_source: str, progress: bool
) -> dict[str, RowReader | EpisodeRows]:
    """One reader per source camera: its feature cache, its frame cache, or its episode files."""
    readers: dict[str, RowReader | EpisodeRows] = {}
    for c in dict.fromkeys(c for cs in cams.values() for c in cs):
        if features is not None and c in features:
            readers[c] = RowReader(features[c])
        elif frame_source == "episodes":
            readers[c] = EpisodeRows(info, c)
        else:
            readers[c] = RowReader(frame_cache(info, c, progress))
    return readers


class EpisodeStore:
    """qpos / actions of a set of episodes in RAM; per slot, uint8 frames (from the frame cache) or
    cached trunk features (from the feature cache), read from disk per batch (`SlotFrames`)."""

    def __init__(
        self,
        info: DatasetInfo,
        episodes: Sequence[int],
        slots: Mapping[str, str | Sequence[str]],  # slot -> source camera, or alternatives (multi-view)
        chunk: int,
        features: Mapping[str, np.ndarray] | None = None,  # source camera -> all-frame cache
        poses: Sequence[str] = (),  # slots that also serve their camera pose per frame (`<slot>@pose`)
        progress: bool = False,
        frame_source: str = "cache",  # live frames from the frame cache, or "episodes": the HDF5 files
    ):
        if frame_source not in FRAME_SOURCES:
            raise ValueError(f"unknown frame_source {frame_source!r}; valid: {list(FRAME_SOURCES)}")
        self.chunk = chunk
        spec = info.action_spec or {}
        self.relative = spec.get("frame") == "relative_to_current"
        self.pose_slice = tuple(spec.get("pose_slice", (0, 9)))
        self.serve_state = spec.get("serve_state")
        cams = {s: [c] if isinstance(c, str) else list(c) for s, c in slots.items()}
        self.n_views = {s: len(c) for s, c in cams.items()}
        self.kinds = kinds = _slot_kinds(cams, features)
        qpos, act, lens, rows = [], [], [], []
        pose_parts: dict[str, list[list[np.ndarray]]] = {s: [[] for _ in cams[s]] for s in poses}
        starts = _episode_starts(info)
        for e in episodes:
            with EpisodeReader(info.episodes[e]) as r:
                q, a = r.qpos.astype(np.float32), r.action.astype(np.float32)
                for s in poses:
                    for v, cam in enumerate(cams[s]):
                        pose_parts[s][v].append(episode_camera_poses(r, cam))
            qpos.append(q)
            act.append(a)
            lens.append(len(a))
            rows.append(np.arange(starts[e], starts[e] + len(a)))
        T = max(lens)
        self.lengths = torch.tensor(lens)
        self.offsets = torch.tensor(np.concatenate([[0], np.cumsum(lens)[:-1]]))
        self.rows = np.concatenate(rows)  # store frame -> row of the dataset-wide frame/feature files
        self.qpos = torch.from_numpy(np.concatenate(qpos))  # (N, P) flat over frames
        A = act[0].shape[1]
        padded = np.zeros((len(episodes), T + chunk, A), np.float32)
        for i, a in enumerate(act):
            padded[i, : len(a)] = a
            if self.relative:
                padded[i, len(a) :] = a[-1]  # poses hold still after the end (masked in the loss anyway)
        self.actions = torch.from_numpy(padded)  # (E, T + K, A)
        self.full_qpos = self.qpos
        if self.serve_state is not None:
            self.qpos = self.qpos[:, list(self.serve_state)].contiguous()
        # per slot, read on demand: (N, ...); a multi-view slot (V, N, ...), view 0 = the training view
        readers = _camera_readers(info, cams, features, frame_source, progress)
        self.frames = {
            s: SlotFrames([readers[c] for c in cs], self.rows, kinds[s] == "image") for s, cs in cams.items()
        }
        self.poses = {
            s: torch.from_numpy(np.concatenate(v[0]))
            if len(v) == 1
            else torch.from_numpy(np.stack([np.concatenate(x) for x in v]))
            for s, v in pose_parts.items()
        }
        self.raw_qpos, self.raw_actions = self.qpos.numpy(), np.concatenate(act)
        if self.relative:  # the normaliser sees what the policy predicts: chunks relative to t
            g = torch.Generator().manual_seed(0)
            ep = torch.randint(len(lens), (2048,), generator=g)
            t = (torch.rand(2048, generator=g) * self.lengths[ep]).long()
            self.raw_actions = self._relative(ep, t).reshape(-1, A).numpy()

    def _relative(self, ep: Tensor, t: Tensor) -> Tensor:
        """(B, K, A) chunks with poses expressed in the end-effector frame at t: T_t^-1 T_{t+k}."""
        a, b = self.pose_slice
        steps = t[:, None] + torch.arange(self.chunk)[None]
        actions = self.actions[ep[:, None], steps].clone()
        cur = _vec_to_pose(self.full_qpos[self.offsets[ep] + t][:, a:b])  # (B, 4, 4)
        rel = torch.linalg.inv(cur)[:, None] @ _vec_to_pose(actions[..., a:b])
        actions[..., a:b] = _pose_to_vec(rel)
        return actions

    @property
    def n_frames(self) -> int:
        return int(self.lengths.sum())

    def gather(
        self, ep: Tensor, t: Tensor, norm: Normalizer, views: Mapping[str, Tensor] | None = None
    ) -> dict[str, Any]:
        """Batch for (episode index, step) pairs, normalised; `views` picks a multi-view slot's camera
        per sample (default: view 0, the training view)."""
        flat = self.offsets[ep] + t
        steps = t[:, None] + torch.arange(self.chunk)[None]
        actions = self._relative(ep, t) if self.relative else self.actions[ep[:, None], steps]
        is_pad = steps >= self.lengths[ep][:, None]
        obs = {}
        for s, fr in self.frames.items():
            v = views.get(s) if views is not None and self.n_views[s] > 1 else None
            x = fr.read(flat, v)  # view 0 by default
            obs[s] = x.float().div_(255) if self.kinds[s] == "image" else x.float()
        for s, ps in self.poses.items():
            if self.n_views[s] > 1:
                v = views[s] if views is not None and s in views else torch.zeros_like(flat)
                obs[pose_key(s)] = ps[v, flat]
            else:
                obs[pose_key(s)] = ps[flat]
        return {
            "qpos": norm.norm_qpos(self.qpos[flat]),
            "actions": norm.norm_action(actions),
            "is_pad": is_pad,
            "obs": obs,
        }


def _vec_to_pose(v: Tensor) -> Tensor:
    """(..., 9) xyz + two rotation columns → (..., 4, 4) (Gram-Schmidt), as vil.hardware.actions."""
    x = torch.nn.functional.normalize(v[..., 3:6], dim=-1)
    y = v[..., 6:9] - (x * v[..., 6:9]).sum(-1, keepdim=True) * x
    y = torch.nn.functional.normalize(y, dim=-1)
    T = torch.zeros(*v.shape[:-1], 4, 4, dtype=v.dtype)
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3] = x, y, torch.linalg.cross(x, y), v[..., :3]
    T[..., 3, 3] = 1
    return T


def _pose_to_vec(T: Tensor) -> Tensor:
    return torch.cat([T[..., :3, 3], T[..., :3, 0], T[..., :3, 1]], -1)


def episode_camera_poses(reader: EpisodeReader, cam: str) -> np.ndarray:
    """(T, 13) pose vectors (vil.models.plucker) of camera `cam` at every step of a simulated episode:
    from its recorded camera path (moving cameras too), else its recorded static pose."""
    from vil.models.plucker import pose_vector

    a, T = reader.attrs, len(reader)
    path_cfg = (a.get("camera_paths") or {}).get(cam)
    if path_cfg is not None:
        from vil.sim.viewpoints import path_from_config

        path = path_from_config(path_cfg)
        return np.stack([pose_vector(vp.position, vp.rotation, vp.fovy) for vp in map(path.at, range(T))])
    c = (a.get("cameras") or {}).get(cam)
    if c is None or "xmat" not in c:
        raise ValueError(
            f"{reader.path}: no recorded pose for camera {cam!r} (camera-pose conditioning needs one)"
        )
    return np.tile(pose_vector(c["position"], c["xmat"], c["fovy"]), (T, 1))


def _episode_lengths(info: DatasetInfo) -> list[int]:
    out = []
    for p in info.episodes:
        with EpisodeReader(p) as r:
            out.append(len(r))
    return out


def _episode_starts(info: DatasetInfo) -> list[int]:
    return np.concatenate([[0], np.cumsum(_episode_lengths(info))[:-1]]).astype(int).tolist()


class Batches(Dataset):
    """Whole batches by key: a key is (episode indices, steps, views) drawn by a sampler in the main
    process (`RandomFrames`, `FixedFrames`); `batch_size=None` DataLoaders gather them, in worker
    processes or not, into the same tensors."""

    def __init__(self, store: EpisodeStore, norm: Normalizer):
        self.store, self.norm = store, norm

    def __getitem__(self, key: tuple[Tensor, Tensor, dict[str, Tensor] | None]) -> dict[str, Any]:
        ep, t, views = key
        return self.store.gather(ep, t, self.norm, views)


class RandomFrames(Sampler):
    """`steps` batch keys of random (episode, t[, views]); mode "episodes" = one random frame per
    episode per pass. Epoch k's keys depend only on (seed, k); `epoch` (a plain attribute, settable)
    is the epoch the next iteration draws, and each iteration advances it by one. `start` batches of
    the next iteration are drawn but not yielded (a run resumed mid-epoch continues the epoch's
    stream where it stopped), then it is 0 again; `state_dict`/`load_state_dict` carry both."""

    def __init__(
        self, store: EpisodeStore, batch: int, steps: int, mode: str, seed: int, rank: int = 0, world: int = 1
    ):
        if batch % world:
            raise ValueError(
                f"trainer.batch_size={batch} is the global batch of {world} processes: it must divide by "
                f"{world} (e.g. {batch - batch % world or world})"
            )
        self.lengths, self.n_views = store.lengths, dict(store.n_views)
        self.batch, self.steps, self.mode, self.seed = batch, steps, mode, seed
        # DDP: every process draws the one-process keys of the global batch and keeps its own slice,
        # so the averaged gradient is that of the one-process batch
        self.rank, self.world = rank, world
        self.epoch, self.start = 0, 0

    def __len__(self) -> int:
        return self.steps

    def state_dict(self) -> dict[str, int]:
        return {"epoch": int(self.epoch), "start": int(self.start)}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        self.epoch, self.start = int(state["epoch"]), int(state.get("start", 0))

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 100003 + self.epoch)
        skip, self.epoch, self.start = self.start, self.epoch + 1, 0
        E = len(self.lengths)
        for i in range(self.steps):
            if self.mode == "episodes":
                ep = torch.randperm(E, generator=g)[: self.batch]
            else:
                ep = torch.randint(E, (self.batch,), generator=g)
            t = (torch.rand(len(ep), generator=g) * self.lengths[ep]).long()
            views = {s: torch.randint(n, (len(ep),), generator=g) for s, n in self.n_views.items() if n > 1}
            if self.world > 1:
                b = len(ep) // self.world
                part = slice(self.rank * b, (self.rank + 1) * b)
                ep, t, views = ep[part], t[part], {s: v[part] for s, v in views.items()}
            if i >= skip:
                yield ep, t, views


class FixedFrames(Sampler):
    """Deterministic validation batch keys: `per_episode` evenly spaced frames of every episode."""

    def __init__(self, store: EpisodeStore, batch: int, per_episode: int):
        eps, ts = [], []
        for e, n in enumerate(store.lengths.tolist()):
            for t in np.linspace(0, n - 1, per_episode).astype(int):
                eps.append(e)
                ts.append(int(t))
        self.ep, self.t, self.batch = torch.tensor(eps), torch.tensor(ts), batch

    def __len__(self) -> int:
        return math.ceil(len(self.ep) / self.batch)

    def __iter__(self):
        for i in range(0, len(self.ep), self.batch):
            yield self.ep[i : i + self.batch], self.t[i : i + self.batch], None


def _check_settings(info, slots, val_slots, epoch_mode, num_workers, frame_source) -> None:
    """The data module's settings, checked before anything is read: each bad one named with the
    valid choices (a camera slot names a camera the dataset did not record: the recorded ones)."""
    if epoch_mode not in ("steps", "episodes"):
        raise ValueError(f"unknown epoch_mode {epoch_mode!r}; valid: ['episodes', 'steps']")
    if int(num_workers) < 0:
        raise ValueError(f"num_workers must be >= 0, got {num_workers}")
    if frame_source not in FRAME_SOURCES:
        raise ValueError(f"unknown frame_source {frame_source!r}; valid: {list(FRAME_SOURCES)}")

    def flat(m):
        return [c for v in (m or {}).values() for c in ([v] if isinstance(v, str) else v)]

    missing = sorted({c for c in [*flat(slots), *flat(val_slots)] if c not in info.cameras})
    if missing:
        raise ValueError(
            f"{info.root}: cameras {missing} were not recorded; recorded cameras: {info.cameras}"
        )


class EpisodeDataModule(L.LightningDataModule):
    """Train / validation loaders over an episode dataset.

    `num_workers` DataLoader processes gather the batches (0: the main process); the batches are the
    same for any number. `device` (default: CUDA if available, else the CPU) runs the backbones for the
    feature caches and feature statistics, `feature_batch` frames at a time. Live frames come from the
    frame cache (`frame_source="cache"`: an uncompressed copy beside the data, built once) or straight
    from the episode files (`"episodes"`: no copy on disk, a chunk decompressed per frame read); the
    batches are the same either way."""

    def __init__(
        self,
        info: DatasetInfo,
        slots: Mapping[str, str],
        chunk: int,
        normalizer: Normalizer,
        backbones: Mapping[str, Backbone],  # slot -> backbone (for the cache and feature statistics)
        batch_size: int = 32,
        steps_per_epoch: int = 100,
        epoch_mode: str = "steps",
        train_split: float = 0.8,
        split_seed: int = 0,
        val_slots: Mapping[str, str] | None = None,
        val_frames_per_episode: int = 10,
        cache_features: bool = True,
        seed: int = 0,
        progress: bool = True,
        feature_stat_frames: int = 512,
        pose_slots: Sequence[str] = (),
        num_workers: int = 0,
        device: torch.device | str | None = None,
        feature_batch: int = 64,
        frame_source: str = "cache",
        skip_bad_episodes: bool = False,
        feature_stats: Mapping[str, FeatureStats] | None = None,
    ):
        super().__init__()
        _check_settings(info, slots, val_slots, epoch_mode, num_workers, frame_source)
        self.pose_slots = list(pose_slots)
        self.info, self.slots, self.chunk, self.norm = info, dict(slots), chunk, normalizer
        self.backbones, self.batch_size, self.steps_per_epoch = backbones, batch_size, steps_per_epoch
        # slot -> where its feature statistics go (the policy's encoder.stats; default: one per slot)
        self.feature_stats = (
            dict(feature_stats)
            if feature_stats is not None
            else {s: FeatureStats(backbones[s].trunk_channels, pool=s) for s in self.slots if s in backbones}
        )
        self.epoch_mode, self.seed, self.progress = epoch_mode, seed, progress
        # validation: the training view only (view 0 of a multi-view slot) unless told otherwise
        self.val_slots = dict(val_slots or {s: c if isinstance(c, str) else c[0] for s, c in slots.items()})
        self.val_frames = val_frames_per_episode
        self.cache = cache_features
        self.stat_frames = int(feature_stat_frames)  # training frames sampled for the feature statistics
        self.num_workers = int(num_workers)
        self.device = torch.device(device) if device is not None else default_device()
        self.feature_batch = int(feature_batch)
        self.frame_source = frame_source
        self.train_eps, self.val_eps = split_episodes(len(info.episodes), train_split, split_seed)
        self.skipped_episodes = self._drop_bad_episodes(skip_bad_episodes)
        self.train_sampler: RandomFrames | None = None  # the last train_dataloader's
        self._sampler_to_load: dict[str, int] | None = None  # from a resumed checkpoint
        self._setup_done = False

    def _drop_bad_episodes(self, skip: bool) -> list[dict[str, Any]]:
        """Check /action, /observations/qpos and /observations/qvel of every episode for NaN/Inf.

        A bad episode raises NonFiniteError (file, field, first bad index), or with `skip` is dropped
        with a warning. The by-episode split is drawn over all of the manifest's episodes first (as for a
        clean dataset), then a skipped episode leaves its side: no other episode changes sides (a side
        left empty takes the other side's episodes, i.e. training and validation share them). Returns
        [{index, file, field, first_bad_index, reason}] (`skipped_episodes`)."""
        skipped = []
        for i in sorted({*self.train_eps, *self.val_eps}):
            with EpisodeReader(self.info.episodes[i]) as r:
                try:
                    r.check_finite()
                except NonFiniteError as e:
                    if not skip:
                        raise
                    skipped.append(
                        {
                            "index": i,
                            "file": Path(e.path).name,
                            "field": e.field,
                            "first_bad_index": list(e.index),
                            "reason": str(e).split(". Re-record")[0],
                        }
                    )
        if not skipped:
            return []
        bad = {s["index"] for s in skipped}
        warnings.warn(
            f"{self.info.root}: skipped {len(skipped)} episode(s) with non-finite data "
            f"(loader.skip_bad_episodes=true): " + "; ".join(s["reason"] for s in skipped),
            stacklevel=2,
        )
        train = [e for e in self.train_eps if e not in bad]
        val = [e for e in self.val_eps if e not in bad]
        if not train and not val:
            raise ValueError(
                f"{self.info.root}: every episode holds non-finite data "
                f"(skipped: {[s['file'] for s in skipped]}); nothing left to train on"
            )
        # a side left empty takes the other's episodes (as split_episodes validates on the training set)
        self.train_eps, self.val_eps = (train or val), (val or train)
        return skipped

    def cached_slots(self) -> dict[str, bool]:
        return {s: bool(self.cache and self.backbones[s].freeze) for s in self.slots}

    def setup(self, stage: str | None = None) -> None:
        if self._setup_done:
            return
        use = self.cached_slots()
        feats = {}
        for slots in (self.slots, self.val_slots):  # validation may read another camera into a slot
            for s, cams in slots.items():
                for cam in [cams] if isinstance(cams, str) else cams:
                    if use.get(s, False) and cam not in feats:
                        feats[cam] = feature_cache(
                            self.info,
                            cam,
                            self.backbones[s],
                            batch=self.feature_batch,
                            progress=self.progress,
                            device=self.device,
                        )
        kw = {"poses": self.pose_slots, "progress": self.progress, "frame_source": self.frame_source}
        self.train_store = EpisodeStore(self.info, self.train_eps, self.slots, self.chunk, feats, **kw)
        self.val_store = EpisodeStore(self.info, self.val_eps, self.val_slots, self.chunk, feats, **kw)
        self.norm.fit(self.train_store.raw_qpos, self.train_store.raw_actions)
        self._fit_feature_stats(feats)
        if self.epoch_mode == "episodes":
            self.steps_per_epoch = math.ceil(len(self.train_eps) / self.batch_size)
        self._setup_done = True

    @torch.no_grad()
    def _fit_feature_stats(self, feats: Mapping[str, np.ndarray]) -> None:
        """Per-channel mean/std of raw trunk features over (a sample of) training frames, into each
        slot's `FeatureStats`: per slot, or over every slot of one pool (`FeatureStats.pool`: the
        cameras of a shared trunk, with `encoder.feature_stats=pooled`), the same number of frames from
        each. Live frames go through the backbone on `self.device`, `feature_batch` at a time."""
        pools: dict[str, list[str]] = {}
        for s in self.slots:
            pools.setdefault(self.feature_stats[s].pool or s, []).append(s)
        for slots in pools.values():
            parts = [self._raw_sample(s) for s in slots]
            # one slot: its features as sampled, not a copy (a contiguous copy sums in another order, and
            # one trunk per camera must keep the version-1 statistics bit for bit)
            x = parts[0] if len(parts) == 1 else torch.cat(parts, 1)
            mean, std = x.mean(1), x.std(1).clamp_min(1e-3)
            for s in slots:
                self.feature_stats[s].set(mean, std)

    def _raw_sample(self, s: str) -> Tensor:
        """(channels, samples): raw trunk features of up to `stat_frames` training frames of slot `s`
        (every training view of a multi-view slot: sample i = view * n + frame), positions flattened."""
        bb = self.backbones[s]
        g = torch.Generator().manual_seed(0)
        fr, n = self.train_store.frames[s], len(self.train_store.rows)
        idx = torch.randperm(self.train_store.n_views[s] * n, generator=g)[: self.stat_frames]
        view, flat, B = idx // n, idx % n, self.feature_batch
        parts = [(flat[i : i + B], view[i : i + B]) for i in range(0, len(idx), B)]
        if self.train_store.kinds[s] == "image":
            with _on_device(bb, self.device):
                x = torch.cat([bb.trunk_forward(fr.read(*p).to(self.device).float().div(255)) for p in parts])
        else:
            x = torch.cat([fr.read(*p) for p in parts]).float()
        return x.transpose(0, 1).reshape(x.shape[1], -1).cpu()

    def kinds(self) -> dict[str, str]:
        return dict(self.train_store.kinds)

    def _loader(self, store: EpisodeStore, sampler: Sampler, persistent: bool) -> DataLoader:
        # the batches are normalised with a CPU snapshot of the normaliser as it stands now (the
        # policy's copy may move to the GPU; workers get their own copy anyway)
        norm = copy.deepcopy(self.norm).cpu()
        n = self.num_workers
        return DataLoader(
            Batches(store, norm),
            sampler=sampler,
            batch_size=None,
            num_workers=n,
            persistent_workers=persistent and n > 0,
        )

    def train_dataloader(self) -> DataLoader:
        t = getattr(self, "trainer", None)
        rank, world = (t.global_rank, t.world_size) if t is not None else (0, 1)
        self.train_sampler = RandomFrames(
            self.train_store, self.batch_size, self.steps_per_epoch, self.epoch_mode, self.seed, rank, world
        )
        # a resumed fit continues the batch stream at its step: epoch k, batch i is step k * steps + i
        state = self._sampler_to_load or self._sampler_state(int(t.global_step) if t is not None else 0)
        self.train_sampler.load_state_dict(state)
        self._sampler_to_load = None
        return self._loader(self.train_store, self.train_sampler, persistent=True)

    def _sampler_state(self, step: int) -> dict[str, int]:
        """The training sampler's state before the batch of optimiser step `step` (one batch a step)."""
        return {"epoch": step // self.steps_per_epoch, "start": step % self.steps_per_epoch}

    def state_dict(self) -> dict[str, Any]:
        # saved in every checkpoint (Lightning calls it): where the batch stream stands at its step
        t = getattr(self, "trainer", None)
        return {"train_sampler": self._sampler_state(int(t.global_step))} if t is not None else {}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self._sampler_to_load = state.get("train_sampler")  # the next train_dataloader starts there

    def val_dataloader(self) -> DataLoader:
        return self._loader(
            self.val_store, FixedFrames(self.val_store, 64, self.val_frames), persistent=False
        )
