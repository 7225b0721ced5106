"""Frozen trunks' feature caches: a camera slot whose backbone trunk is frozen (and no augmentation) is
served from a cache of trunk features computed once per (dataset, camera, backbone, weights, init_seed,
image size, crop) and stored as fp16 in `<dataset>/features/<camera>-<backbone>-s<seed>-<H>x<W>-<digest>.npy`;
any change of those inputs changes the cache key (`cache_key`), and the key is written beside the file
(`.json`). The cache is computed on the training device, `batch` frames at a time, under the frame
cache's lock and atomic rename (vil.data.frames); a killed build syncs the episodes it finished and a
rerun goes on from them (same key, frame count and batch: the remaining batches are those an
uninterrupted build computes).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vil.core.io import atomic_write_json, read_json
from vil.core.runtime import default_device, module_device
from vil.data.dataset import DatasetInfo
from vil.data.episode import EpisodeReader
from vil.data.frames import NpyWriter, build_lock, episode_lengths, read_frames
from vil.models.backbones import Backbone

__all__ = ["CACHE_VERSION", "cache_key", "feature_cache", "feature_cache_path", "on_device"]

CACHE_VERSION = 1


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


def feature_cache_path(info: DatasetInfo, cam: str, bb: Backbone) -> tuple[Path, dict[str, Any]]:
    """Where `feature_cache` keeps the features of (`info`, `cam`, `bb`), and the key it names."""
    with EpisodeReader(info.episodes[0]) as r:
        hw = tuple(r.images(cam).shape[:2])
    key = cache_key(info, cam, bb, hw)
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return info.root / "features" / f"{cam}-{bb.name}-s{bb.init_seed}-{hw[0]}x{hw[1]}-{digest}.npy", key


@contextlib.contextmanager
def on_device(m: torch.nn.Module, device: torch.device) -> Iterator[None]:
    """Run the block with `m` on `device`, then put it back where it was."""
    before = module_device(m)
    m.to(device)
    try:
        yield
    finally:
        m.to(before)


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
    total = sum(episode_lengths(info))
    tmp, progress_file = (
        path.with_name(path.name + ".partial.npy"),
        path.with_name(path.name + ".partial.json"),
    )
    for stale in path.parent.glob(path.name + ".partial-*"):  # per-process files of older builds
        stale.unlink(missing_ok=True)  # (under the build lock: no builder of this file is alive)
    done, writer = _resumable(progress_file, tmp, key, total, batch), None
    if done:
        try:
            writer = NpyWriter(path, (total, *done["row_shape"]), np.float16, tmp, resume_rows=done["rows"])
        except ValueError:  # a temporary file that does not hold what its record says: start over
            done = None
    start = done["episodes"] if done else 0
    was_training = bb.training
    try:
        with on_device(bb, device):
            bb.eval()
            eps = tqdm(total=len(info.episodes), initial=start, desc=f"features {cam}/{bb.name}",
                       disable=not progress, leave=False)  # fmt: skip
            for k, ep in enumerate(info.episodes[start:], start):
                with EpisodeReader(ep) as r:
                    ims = r.images(cam)
                    for i in range(0, len(ims), batch):  # batches within an episode, as always
                        frames = read_frames(ims, i, min(i + batch, len(ims)))
                        x = torch.from_numpy(frames).to(device).permute(0, 3, 1, 2).float().div_(255)
                        f = bb.trunk_forward(x).to(torch.float16).cpu().numpy()
                        if writer is None:
                            writer = NpyWriter(path, (total, *f.shape[1:]), np.float16, tmp)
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
    Whether its temporary file holds the rows it records is `NpyWriter`'s check on reopening it."""
    try:
        done = read_json(progress_file)
    except (OSError, ValueError):  # absent, or cut short by a kill: start over
        return None
    want = {"key": json.loads(json.dumps(key)), "total": total, "batch": batch}
    return done if tmp.exists() and all(done.get(k) == v for k, v in want.items()) else None
