"""The frozen-feature cache under a parallel sweep: a cell that needs a cache another process is
building waits for it and loads that file instead of computing the features a second time."""

from __future__ import annotations

import threading

import numpy as np

from vil.data.datamodule import build_lock, feature_cache, feature_cache_path, load_dataset_info
from vil.data.episode import EpisodeReader
from vil.models.backbones import build_backbone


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
