"""A dataset's frames read by row from disk: the frame cache and the readers that serve them.
A camera's frame cache, `<dataset>/frames/<camera>-<H>x<W>-<digest>.npy`, holds its frames of all
episodes as recorded (uint8 (N, H, W, 3)), is named by the episode files (re-recorded ones make a new
cache) and is built once, under an exclusive lock on `<cache>.lock` that parallel cells wait on, into a
temporary file renamed when complete. `RowReader` reads rows of it or of a feature cache by positional
reads, not a memory map, so pages stay in the kernel's shared page cache, not in any process's RSS;
`EpisodeRows` reads the episode files instead (`frame_source="episodes"`), and `SlotFrames` serves a
slot's rows as tensors. User guide: docs/configs.md (Trainer: precision, devices and memory)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from vil.data.dataset import DatasetInfo, file_id
from vil.data.episode import EpisodeError, EpisodeReader

__all__ = [
    "FRAME_SOURCES",
    "EpisodeRows",
    "NpyWriter",
    "RowReader",
    "SlotFrames",
    "build_lock",
    "episode_lengths",
    "episode_starts",
    "frame_cache",
    "frame_cache_path",
    "read_frames",
]

FRAME_CACHE_VERSION = 1
FRAME_SOURCES = ("cache", "episodes")  # where live frames are read from: the frame cache, the episode files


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


class NpyWriter:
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


def read_frames(ims, i: int, j: int) -> np.ndarray:
    """Frames i..j-1 (uint8 (n, H, W, 3)) of one camera of an open episode."""
    if ims.lens is not None:  # JPEG: decoded one by one
        return np.stack([ims[t] for t in range(i, j)])
    try:
        return ims.ds[i:j]
    except OSError as e:
        raise EpisodeError(f"{ims.path}: frames {i}..{j - 1} of {ims.ds.name} are corrupt ({e})") from e


def episode_lengths(info: DatasetInfo) -> list[int]:
    """Frames per episode of the dataset, in the manifest's order."""
    out = []
    for p in info.episodes:
        with EpisodeReader(p) as r:
            out.append(len(r))
    return out


def episode_starts(info: DatasetInfo) -> list[int]:
    """Row of each episode's first frame in the dataset-wide frame and feature files."""
    return np.concatenate([[0], np.cumsum(episode_lengths(info))[:-1]]).astype(int).tolist()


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
        "episodes": [file_id(p) for p in info.episodes],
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

    total = sum(episode_lengths(info))
    H, W = key["image_hw"]
    writer = NpyWriter(path, (total, H, W, 3), np.uint8)
    try:
        for ep in tqdm(info.episodes, desc=f"frames {cam}", disable=not progress, leave=False):
            with EpisodeReader(ep) as r:
                ims = r.images(cam)
                if tuple(ims.shape) != (H, W, 3):
                    raise ValueError(f"{ep}: camera {cam!r} frames are {ims.shape}, episode 0's {(H, W, 3)}")
                for i in range(0, len(ims), block):
                    writer.write(read_frames(ims, i, min(i + block, len(ims))))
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
        lens = episode_lengths(info)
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
