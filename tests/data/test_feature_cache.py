"""The frozen-feature cache under a parallel sweep: a cell that needs a cache another process is
building waits for it and loads that file instead of computing the features a second time."""

from __future__ import annotations

import json
import os
import threading

import numpy as np

from vil.data.dataset import load_dataset_info
from vil.data.episode import EpisodeReader
from vil.data.frames import build_lock
from vil.models.backbones import build_backbone
from vil.training.features import feature_cache, feature_cache_path


def test_a_cache_being_built_elsewhere_is_waited_for_and_loaded_not_recomputed(train_cfg):
    info = load_dataset_info(train_cfg().data.dir)
    cam = info.cameras[0]
    bb = build_backbone("resnet18", init_seed=7)  # a key no other test builds
    path, _ = feature_cache_path(info, cam, bb)
    path.parent.mkdir(exist_ok=True)
    assert not path.exists()
    out: list[np.ndarray] = []
    worker = threading.Thread(target=lambda: out.append(feature_cache(info, cam, bb, progress=False)))
    # the lock stands for another process building the cache (flock: a second open file blocks,
    # within one process as across processes)
    with build_lock(path.with_suffix(".lock")):
        worker.start()
        worker.join(timeout=2.0)
        assert worker.is_alive(), "feature_cache did not wait for the builder holding the lock"
        theirs = np.full((3, 5), 7, dtype=np.float16)  # not what the trunk gives: proves a load
        np.save(path, theirs)
    worker.join(timeout=60)
    assert not worker.is_alive() and len(out) == 1
    np.testing.assert_array_equal(out[0], theirs)
    path.unlink()
    # with nobody holding the lock it builds the real features: one row per frame of the dataset
    built = feature_cache(info, cam, bb, progress=False)
    frames = 0
    for ep in info.episodes:
        with EpisodeReader(ep) as r:
            frames += r.qpos.shape[0]
    assert built.shape[0] == frames > 3 and built.dtype == np.float16 and np.abs(built).max() > 0
    path.unlink()


def test_a_killed_build_goes_on_from_its_last_episode_and_ends_as_an_uninterrupted_one(train_cfg):
    """A feature cache takes up to ~50 min on one core (ViT-S): a build stopped part-way (the session's
    end, Ctrl-C) keeps what it synced and the next build computes only the episodes after it; the file is
    byte for byte the one an uninterrupted build writes (the same batches, each episode's own)."""
    info = load_dataset_info(train_cfg().data.dir)
    cam = info.cameras[0]
    bb = build_backbone("resnet18", init_seed=11)  # a key no other test builds
    path, _ = feature_cache_path(info, cam, bb)
    batch = 16  # several batches per episode
    n_eps = len(info.episodes)
    assert n_eps >= 2
    whole = np.array(feature_cache(info, cam, bb, batch=batch, progress=False))
    path.unlink()
    calls = {"n": 0}
    forward = bb.trunk_forward
    stop_after = sum(-(-n // batch) for n in _lengths(info)[:1]) + 1  # into the second episode

    def counted(x):
        calls["n"] += 1
        if calls["n"] > stop_after and stop:
            raise KeyboardInterrupt  # what a kill leaves: no commit, no clean-up
        return forward(x)

    bb.trunk_forward = counted
    stop = True
    try:
        feature_cache(info, cam, bb, batch=batch, progress=False)
    except KeyboardInterrupt:
        # while the traceback still holds the build's frames (a REPL keeps it as sys.last_traceback),
        # its temporary file is already closed: no handle left to write into the file a resume uses
        assert str(path.with_name(path.name + ".partial.npy")) not in _open_files()
    else:
        raise AssertionError("the build was not interrupted")
    partial = path.with_name(path.name + ".partial.json")
    assert not path.exists() and partial.exists()
    assert json.loads(partial.read_text())["episodes"] == 1
    stop, calls["n"] = False, 0
    resumed = np.array(feature_cache(info, cam, bb, batch=batch, progress=False))
    assert calls["n"] == sum(-(-n // batch) for n in _lengths(info)[1:])  # only the episodes left
    np.testing.assert_array_equal(resumed, whole)
    assert not partial.exists() and not list(path.parent.glob(path.name + ".partial*"))
    # a record of another batch size is not gone on with: those batches would differ
    path.unlink()
    stop, calls["n"] = True, 0
    try:
        feature_cache(info, cam, bb, batch=batch, progress=False)
    except KeyboardInterrupt:
        pass
    stop, calls["n"] = False, 0
    other = np.array(feature_cache(info, cam, bb, batch=8, progress=False))
    assert calls["n"] == sum(-(-n // 8) for n in _lengths(info))  # built from the start
    assert other.shape == whole.shape
    path.unlink()


def _lengths(info) -> list[int]:
    out = []
    for ep in info.episodes:
        with EpisodeReader(ep) as r:
            out.append(r.qpos.shape[0])
    return out


def _open_files() -> list[str]:
    out = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            out.append(os.readlink(f"/proc/self/fd/{fd}"))
        except FileNotFoundError:  # the listing's own descriptor, closed by now
            pass
    return out
