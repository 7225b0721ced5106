"""Frames streamed from disk: batches equal the old in-RAM gather bit for bit with any number of
DataLoader workers; feature caches and statistics are computed on the training device, in batches,
and on the CPU equal the old whole-episode computation."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from vil.data.dataset import load_dataset_info
from vil.data.episode import EpisodeReader
from vil.data.frames import EpisodeRows, RowReader, SlotFrames, frame_cache
from vil.models.backbones import build_backbone
from vil.models.normalizer import Normalizer
from vil.training.datamodule import EpisodeDataModule
from vil.training.features import _build_feature_cache, feature_cache, feature_cache_path
from vil.training.store import RandomFrames

CHUNK = 20


def _module(info, cache: bool, workers: int, seed: int = 3, **kw) -> EpisodeDataModule:
    slots = {c: c for c in info.cameras}
    bbs = {c: build_backbone("resnet18", freeze=True, init_seed=i) for i, c in enumerate(slots)}
    dm = EpisodeDataModule(
        info, slots, CHUNK, Normalizer(info.state_dim, info.action_dim), bbs, batch_size=8,
        steps_per_epoch=5, train_split=1.0, cache_features=cache, seed=seed, progress=False,
        num_workers=workers, device="cpu", **kw,
    )  # fmt: skip
    dm.setup()
    return dm


class _InRam:
    """The old EpisodeStore + RandomFrames: every frame of the episodes in RAM, gathered by indexing."""

    def __init__(self, info, episodes, slots, features=None):
        qpos, act, lens, starts, n = [], [], [], {}, 0
        for e, p in enumerate(info.episodes):
            starts[e] = n
            with EpisodeReader(p) as r:
                n += len(r)
        frames = {s: [] for s in slots}
        for e in episodes:
            with EpisodeReader(info.episodes[e]) as r:
                q, a = r.qpos.astype(np.float32), r.action.astype(np.float32)
                for s, cam in slots.items():
                    if features is not None:
                        frames[s].append(np.asarray(features[cam][starts[e] : starts[e] + len(a)]))
                    else:
                        frames[s].append(r.images(cam).all().transpose(0, 3, 1, 2))
            qpos.append(q)
            act.append(a)
            lens.append(len(a))
        self.lengths = torch.tensor(lens)
        self.offsets = torch.tensor(np.concatenate([[0], np.cumsum(lens)[:-1]]))
        self.qpos = torch.from_numpy(np.concatenate(qpos))
        padded = np.zeros((len(episodes), max(lens) + CHUNK, act[0].shape[1]), np.float32)
        for i, a in enumerate(act):
            padded[i, : len(a)] = a
        self.actions = torch.from_numpy(padded)
        self.frames = {s: torch.from_numpy(np.concatenate(v)) for s, v in frames.items()}
        self.image = features is None

    def gather(self, ep, t, norm):
        flat = self.offsets[ep] + t
        steps = t[:, None] + torch.arange(CHUNK)[None]
        obs = {
            s: fr[flat].float().div_(255) if self.image else fr[flat].float() for s, fr in self.frames.items()
        }
        return {
            "qpos": norm.norm_qpos(self.qpos[flat]),
            "actions": norm.norm_action(self.actions[ep[:, None], steps]),
            "is_pad": steps >= self.lengths[ep][:, None],
            "obs": obs,
        }

    def random_batches(self, norm, batch, steps, seed, epoch):
        g = torch.Generator().manual_seed(seed * 100003 + epoch)
        for _ in range(steps):
            ep = torch.randint(len(self.lengths), (batch,), generator=g)
            t = (torch.rand(len(ep), generator=g) * self.lengths[ep]).long()
            yield self.gather(ep, t, norm)


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys() and a["obs"].keys() == b["obs"].keys()
    for x, y in [*((a[k], b[k]) for k in ("qpos", "actions", "is_pad")), *((a["obs"][s], b["obs"][s]) for s in a["obs"])]:  # fmt: skip
        assert x.dtype == y.dtype and x.shape == y.shape and x.stride() == y.stride()  # memory format too
        assert torch.equal(x, y)


@pytest.mark.parametrize(
    "cache,source",
    [(False, "cache"), (False, "episodes"), (True, "cache")],
    ids=["live-frame-cache", "live-episode-files", "cached-features"],
)
def test_streamed_batches_equal_the_in_ram_gather_with_0_and_2_workers(train_cfg, cache, source):
    info = load_dataset_info(train_cfg().data.dir)
    dm0 = _module(info, cache, workers=0, frame_source=source)
    st = dm0.train_store
    assert set(st.kinds.values()) == {"trunk" if cache else "image"}
    assert all(isinstance(f, SlotFrames) for f in st.frames.values())  # read from disk, not held
    if source == "episodes":
        assert all(isinstance(v, EpisodeRows) for f in st.frames.values() for v in f.views)
    feats = None
    if cache:
        feats = {
            c: np.load(feature_cache_path(info, c, dm0.backbones[c])[0], mmap_mode="r") for c in info.cameras
        }
    ref = _InRam(info, dm0.train_eps, dm0.slots, feats)
    assert torch.equal(torch.from_numpy(st.raw_qpos), ref.qpos)  # the normaliser saw the same data
    want = [list(ref.random_batches(dm0.norm, 8, 5, 3, epoch)) for epoch in (0, 1)]
    dm2 = _module(info, cache, workers=2, frame_source=source)
    for dm in (dm0, dm2):
        loader = dm.train_dataloader()
        assert len(loader) == 5
        for epoch in (0, 1):  # a second pass draws epoch 1's frames
            got = list(loader)
            assert len(got) == 5 and dm.train_sampler.epoch == epoch + 1
            for a, b in zip(got, want[epoch], strict=True):
                _assert_same(a, b)
        val = list(dm.val_dataloader())
        ref_val = [ref.gather(ep, t, dm.norm) for ep, t, _ in dm.val_dataloader().sampler]  # train_split=1
        assert len(val) == len(ref_val) > 0
        for a, b in zip(val, ref_val, strict=True):
            _assert_same(a, b)


def test_random_frames_epoch_is_settable_and_alone_decides_the_draw(train_cfg):
    info = load_dataset_info(train_cfg().data.dir)
    st = _module(info, True, workers=0).train_store
    s = RandomFrames(st, 8, 4, "steps", seed=5)
    for _ in range(3):
        list(s)
    third = list(s)
    fresh = RandomFrames(st, 8, 4, "steps", seed=5)
    fresh.epoch = 3
    again = list(fresh)
    assert fresh.epoch == 4 and len(again) == 4
    for (e1, t1, _), (e2, t2, _) in zip(third, again, strict=True):
        assert torch.equal(e1, e2) and torch.equal(t1, t2)


def test_the_frame_cache_holds_every_frame_and_is_built_once(train_cfg):
    info = load_dataset_info(train_cfg().data.dir)
    cam = info.cameras[0]
    path = frame_cache(info, cam, progress=False)
    mtime = path.stat().st_mtime_ns
    want = []
    for p in info.episodes:
        with EpisodeReader(p) as r:
            want.append(r.images(cam).all())
    want = np.concatenate(want)
    np.testing.assert_array_equal(np.load(path, mmap_mode="r"), want)  # (N, H, W, 3) as recorded
    assert frame_cache(info, cam, progress=False) == path and path.stat().st_mtime_ns == mtime
    assert not list(path.parent.glob("*.partial-*"))
    rr = RowReader(path)
    rows = np.array([5, 6, 7, 0, len(want) - 1, 6])  # a run, a jump back, the last row, a repeat
    np.testing.assert_array_equal(rr.take(rows), want[rows])
    clone = pickle.loads(pickle.dumps(rr))  # a worker gets the path, not the frames
    assert len(pickle.dumps(rr)) < 1000 and clone.path == path
    np.testing.assert_array_equal(clone.take(rows), want[rows])
    with pytest.raises(IndexError):
        rr.take(np.array([len(want)]))


def _old_features(info, cam, bb) -> np.ndarray:
    """The old build: whole episodes in RAM, 64 frames at a time through the trunk on the CPU."""
    bb.eval()
    chunks = []
    with torch.no_grad():
        for ep in info.episodes:
            with EpisodeReader(ep) as r:
                frames = r.images(cam).all()
            for i in range(0, len(frames), 64):
                x = torch.from_numpy(frames[i : i + 64]).permute(0, 3, 1, 2).float().div_(255)
                chunks.append(bb.trunk_forward(x).to(torch.float16).numpy())
    return np.concatenate(chunks)


def test_feature_cache_on_the_cpu_equals_the_old_whole_episode_build(train_cfg):
    info = load_dataset_info(train_cfg().data.dir)
    cam = info.cameras[0]
    bb = build_backbone("resnet18", init_seed=11)  # a key no other test builds
    bb.train()
    path, _ = feature_cache_path(info, cam, bb)
    assert not path.exists()
    try:
        got = feature_cache(info, cam, bb, progress=False, device="cpu")
        assert bb.training and next(bb.parameters()).device.type == "cpu"  # put back as it was
        assert isinstance(got, np.memmap) and got.dtype == np.float16
        np.testing.assert_array_equal(got, _old_features(info, cam, bb))
    finally:
        path.unlink(missing_ok=True)


def test_feature_statistics_equal_the_old_in_ram_computation(train_cfg):
    info = load_dataset_info(train_cfg().data.dir)
    for cache in (False, True):
        dm = _module(info, cache, workers=0, feature_stat_frames=100)
        for s, cam in dm.slots.items():
            bb = dm.backbones[s]
            if cache:
                fr = torch.from_numpy(np.load(feature_cache_path(info, cam, bb)[0]))
            else:
                fr = torch.from_numpy(_InRam(info, dm.train_eps, {s: cam}).frames[s].numpy())
            idx = torch.randperm(len(fr), generator=torch.Generator().manual_seed(0))[:100]
            if cache:
                x = fr[idx].float()
            else:
                imgs = fr[idx].float().div(255)
                with torch.no_grad():
                    x = torch.cat([bb.trunk_forward(imgs[i : i + 64]) for i in range(0, len(imgs), 64)])
            x = x.transpose(0, 1).reshape(x.shape[1], -1)
            st = dm.feature_stats[s]
            assert torch.equal(st.mean, x.mean(1)) and torch.equal(st.std, x.std(1).clamp_min(1e-3))


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_features_and_statistics_on_cuda_match_the_cpu(train_cfg, tmp_path):
    info = load_dataset_info(train_cfg().data.dir)
    cam = info.cameras[0]
    bb = build_backbone("resnet18", init_seed=12)
    _, key = feature_cache_path(info, cam, bb)
    out = {}
    for dev in ("cpu", "cuda"):
        out[dev] = _build_feature_cache(
            info, cam, bb, key, tmp_path / f"{dev}.npy", 64, False, torch.device(dev)
        )
        assert next(bb.parameters()).device.type == "cpu"  # moved back after the build
    cpu, gpu = (np.asarray(out[d], np.float32) for d in ("cpu", "cuda"))
    scale = np.abs(cpu).max()
    assert scale > 0 and np.abs(gpu - cpu).max() <= 2e-2 * scale and np.abs(gpu - cpu).mean() <= 2e-3 * scale
    stats = {}
    for dev in ("cpu", "cuda"):
        dm = _module(info, False, workers=0, feature_stat_frames=128)
        dm.device = torch.device(dev)
        dm._fit_feature_stats({})
        stats[dev] = [(dm.feature_stats[s].mean.clone(), dm.feature_stats[s].std.clone()) for s in dm.slots]
        assert all(st.mean.device.type == "cpu" for st in dm.feature_stats.values())
    for (mc, sc), (mg, sg) in zip(stats["cpu"], stats["cuda"], strict=True):
        assert torch.allclose(mc, mg, rtol=2e-2, atol=2e-2 * float(mc.abs().max()))
        assert torch.allclose(sc, sg, rtol=2e-2, atol=2e-2 * float(sc.abs().max()))
