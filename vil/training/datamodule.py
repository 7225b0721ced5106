"""The Lightning data module: train / validation loaders over an episode dataset, and its fitted statistics.
Splits are by episode (`loader.train_split`, 80/20, seeded); an episode holding NaN/Inf is refused, or
dropped from its side with `skip_bad_episodes`. Camera slots are the policy's camera names, each reading
a camera of the dataset (the same name by default; `val_exocentric` lets validation read another view,
the authors' leaky protocol, opt-in only). `setup` builds the frozen-trunk slots' feature caches
(vil.training.features) and the train / validation stores (vil.training.store), and fits the normaliser
on the training store's qpos and actions and each slot's `FeatureStats` on raw trunk features of a
sample of training frames. A checkpoint carries where the training batch stream stands (`state_dict`),
so a resumed fit continues it at its step. User guide: docs/configs.md (`loader`)."""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Sampler

from vil.core.runtime import default_device
from vil.data.dataset import DatasetInfo, split_episodes
from vil.data.episode import EpisodeReader, NonFiniteError
from vil.data.frames import FRAME_SOURCES
from vil.models.backbones import Backbone
from vil.models.encoder import FeatureStats
from vil.models.normalizer import Normalizer
from vil.training.features import feature_cache, on_device
from vil.training.store import Batches, EpisodeStore, FixedFrames, RandomFrames

__all__ = ["EpisodeDataModule"]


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
            with on_device(bb, self.device):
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
