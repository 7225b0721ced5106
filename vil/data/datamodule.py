"""Training data: episodes in RAM, batches gathered by tensor indexing, frozen-feature cache.

A sample is (inputs of the configured cameras at t, qpos at t, actions t..t+K with a pad mask).
Splits are by episode (80/20, seeded). Camera slots are the policy's camera names; each slot reads
a source camera of the dataset (the same name by default; `val_exocentric` lets validation read
another view, the authors' leaky protocol, opt-in only).

Frozen-feature path: a slot whose backbone trunk is frozen (and no augmentation) is served from a
cache of trunk features computed once per (dataset, camera, backbone, weights, init_seed, image size)
and stored in `<dataset>/features/`; any change of those inputs changes the cache key. Building a
cache holds an exclusive lock on `<cache>.lock`, so cells of a parallel sweep (Hydra's joblib
launcher, several SLURM jobs on one file system) that need the same cache wait for the first
builder and load its file instead of computing it again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, IterableDataset

from vil.data.episode import EpisodeReader
from vil.data.normalizer import Normalizer
from vil.models.backbones import Backbone
from vil.models.plucker import pose_key

__all__ = ["DatasetInfo", "EpisodeDataModule", "feature_cache", "load_dataset_info"]

CACHE_VERSION = 1


@dataclass
class DatasetInfo:
    root: Path
    episodes: list[Path]
    cameras: list[str]
    action_spec: dict
    state_dim: int
    action_dim: int
    identity: dict


def load_dataset_info(root: str | Path) -> DatasetInfo:
    root = Path(root)
    mpath = root / "manifest.json"
    if not mpath.is_file():
        raise FileNotFoundError(
            f"{root}: no manifest.json; record the dataset first (python -m vil.collect ...)"
        )
    m = json.loads(mpath.read_text())
    eps = [root / e["file"] for e in m["episodes"]]
    with EpisodeReader(eps[0]) as r:
        cams, P, A = r.cameras, r.qpos.shape[1], r.action.shape[1]
        spec = r.attrs.get("spec", {})
    aspec = m.get("action_spec") or spec.get("action") or {}
    if aspec.get("dim", A) != A:
        raise ValueError(f"{root}: declared action dim {aspec.get('dim')} but episodes hold {A}")
    if aspec.get("serve_state") is not None:  # e.g. handheld data: only the gripper is proprioception
        P = len(aspec["serve_state"])
    if aspec.get("frame", "absolute") not in ("absolute", "relative_to_current"):
        raise ValueError(
            f"{root}: unknown action frame {aspec['frame']!r}; valid: ['absolute', 'relative_to_current']"
        )
    ident = json.loads((root / "dataset.json").read_text()) if (root / "dataset.json").exists() else {}
    return DatasetInfo(root, eps, cams, aspec, P, A, ident)


def split_episodes(n: int, train_frac: float, seed: int) -> tuple[list[int], list[int]]:
    perm = np.random.default_rng(seed).permutation(n).tolist()
    k = max(1, int(round(train_frac * n)))
    train, val = sorted(perm[:k]), sorted(perm[k:])
    return train, (val or train)  # with every episode in training, validate on them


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


@torch.no_grad()
def feature_cache(
    info: DatasetInfo, cam: str, bb: Backbone, batch: int = 64, progress: bool = True
) -> np.ndarray:
    """Trunk features of every frame of `cam` (all episodes, in order) as a read-only fp16 memmap."""
    path, key = feature_cache_path(info, cam, bb)
    path.parent.mkdir(exist_ok=True)
    if path.exists():
        return np.load(path, mmap_mode="r")
    with build_lock(path.with_suffix(".lock")):
        if path.exists():  # another process built it while this one waited
            return np.load(path, mmap_mode="r")
        return _build_feature_cache(info, cam, bb, key, path, batch, progress)


def _build_feature_cache(
    info: DatasetInfo, cam: str, bb: Backbone, key: dict[str, Any], path: Path, batch: int, progress: bool
) -> np.ndarray:
    from tqdm import tqdm

    was_training = bb.training
    bb.eval()
    chunks = []
    for ep in tqdm(info.episodes, desc=f"features {cam}/{bb.name}", disable=not progress, leave=False):
        with EpisodeReader(ep) as r:
            frames = r.images(cam).all()
        for i in range(0, len(frames), batch):
            x = torch.from_numpy(frames[i : i + batch]).permute(0, 3, 1, 2).float().div_(255)
            chunks.append(bb.trunk_forward(x).to(torch.float16).numpy())
    bb.train(was_training)
    arr = np.concatenate(chunks)
    tmp = path.with_name(path.name + f".partial-{os.getpid()}.npy")
    np.save(tmp, arr)
    os.replace(tmp, path)
    path.with_suffix(".json").write_text(json.dumps(key, indent=1))
    return np.load(path, mmap_mode="r")


# ------------------------------------------------------------------------------------ the store
class EpisodeStore:
    """qpos / actions of a set of episodes and, per slot, uint8 frames or cached features, in RAM."""

    def __init__(
        self,
        info: DatasetInfo,
        episodes: Sequence[int],
        slots: Mapping[str, str | Sequence[str]],  # slot -> source camera, or alternatives (multi-view)
        chunk: int,
        features: Mapping[str, np.ndarray] | None = None,  # source camera -> all-frame cache
        poses: Sequence[str] = (),  # slots that also serve their camera pose per frame (`<slot>@pose`)
    ):
        self.chunk = chunk
        spec = info.action_spec or {}
        self.relative = spec.get("frame") == "relative_to_current"
        self.pose_slice = tuple(spec.get("pose_slice", (0, 9)))
        self.serve_state = spec.get("serve_state")
        cams = {s: [c] if isinstance(c, str) else list(c) for s, c in slots.items()}
        self.n_views = {s: len(c) for s, c in cams.items()}
        qpos, act, lens = [], [], []
        frames: dict[str, list[list[np.ndarray]]] = {s: [[] for _ in c] for s, c in cams.items()}
        pose_parts: dict[str, list[list[np.ndarray]]] = {s: [[] for _ in cams[s]] for s in poses}
        starts = _episode_starts(info)
        for e in episodes:
            with EpisodeReader(info.episodes[e]) as r:
                q, a = r.qpos.astype(np.float32), r.action.astype(np.float32)
                for s in poses:
                    for v, cam in enumerate(cams[s]):
                        pose_parts[s][v].append(episode_camera_poses(r, cam))
                for s, cs in cams.items():
                    for v, cam in enumerate(cs):
                        if features is not None and cam in features:
                            frames[s][v].append(np.asarray(features[cam][starts[e] : starts[e] + len(a)]))
                        else:
                            frames[s][v].append(r.images(cam).all().transpose(0, 3, 1, 2))
            qpos.append(q)
            act.append(a)
            lens.append(len(a))
        T = max(lens)
        self.lengths = torch.tensor(lens)
        self.offsets = torch.tensor(np.concatenate([[0], np.cumsum(lens)[:-1]]))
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
        # (N, ...) per slot; a multi-view slot holds (V, N, ...), view 0 = the training view
        self.frames = {
            s: torch.from_numpy(np.concatenate(v[0]))
            if len(v) == 1
            else torch.from_numpy(np.stack([np.concatenate(x) for x in v]))
            for s, v in frames.items()
        }
        self.poses = {
            s: torch.from_numpy(np.concatenate(v[0]))
            if len(v) == 1
            else torch.from_numpy(np.stack([np.concatenate(x) for x in v]))
            for s, v in pose_parts.items()
        }
        kinds = {}
        for s, cs in cams.items():
            cached = {features is not None and c in features for c in cs}
            if len(cached) > 1:
                raise ValueError(f"slot {s!r}: cameras {cs} mix cached features and raw images")
            kinds[s] = "trunk" if cached.pop() else "image"
        self.kinds = kinds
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
            if self.n_views[s] > 1:
                v = views[s] if views is not None and s in views else torch.zeros_like(flat)
                x = fr[v, flat]
            else:
                x = fr[flat]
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


def _episode_starts(info: DatasetInfo) -> list[int]:
    starts, n = [], 0
    for p in info.episodes:
        starts.append(n)
        with EpisodeReader(p) as r:
            n += len(r)
    return starts


class RandomFrames(IterableDataset):
    """`steps` batches of random (episode, t); mode "episodes" = one random frame per episode per pass."""

    def __init__(self, store: EpisodeStore, norm: Normalizer, batch: int, steps: int, mode: str, seed: int):
        self.store, self.norm, self.batch, self.steps, self.mode, self.seed = (
            store,
            norm,
            batch,
            steps,
            mode,
            seed,
        )
        self.epoch = 0

    def __len__(self) -> int:
        return self.steps

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 100003 + self.epoch)
        self.epoch += 1
        E = len(self.store.lengths)
        for _ in range(self.steps):
            if self.mode == "episodes":
                ep = torch.randperm(E, generator=g)[: self.batch]
            else:
                ep = torch.randint(E, (self.batch,), generator=g)
            t = (torch.rand(len(ep), generator=g) * self.store.lengths[ep]).long()
            views = {
                s: torch.randint(n, (len(ep),), generator=g) for s, n in self.store.n_views.items() if n > 1
            }
            yield self.store.gather(ep, t, self.norm, views)


class FixedFrames(IterableDataset):
    """Deterministic validation batches: `per_episode` evenly spaced frames of every episode."""

    def __init__(self, store: EpisodeStore, norm: Normalizer, batch: int, per_episode: int):
        eps, ts = [], []
        for e, n in enumerate(store.lengths.tolist()):
            for t in np.linspace(0, n - 1, per_episode).astype(int):
                eps.append(e)
                ts.append(int(t))
        self.ep, self.t = torch.tensor(eps), torch.tensor(ts)
        self.store, self.norm, self.batch = store, norm, batch

    def __len__(self) -> int:
        return math.ceil(len(self.ep) / self.batch)

    def __iter__(self):
        for i in range(0, len(self.ep), self.batch):
            yield self.store.gather(self.ep[i : i + self.batch], self.t[i : i + self.batch], self.norm)


class EpisodeDataModule(L.LightningDataModule):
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
    ):
        super().__init__()
        self.pose_slots = list(pose_slots)
        if epoch_mode not in ("steps", "episodes"):
            raise ValueError(f"unknown epoch_mode {epoch_mode!r}; valid: ['episodes', 'steps']")

        def flat(m):
            return [c for v in (m or {}).values() for c in ([v] if isinstance(v, str) else v)]

        missing = sorted({c for c in [*flat(slots), *flat(val_slots)] if c not in info.cameras})
        if missing:
            raise ValueError(
                f"{info.root}: cameras {missing} were not recorded; recorded cameras: {info.cameras}"
            )
        self.info, self.slots, self.chunk, self.norm = info, dict(slots), chunk, normalizer
        self.backbones, self.batch_size, self.steps_per_epoch = backbones, batch_size, steps_per_epoch
        self.epoch_mode, self.seed, self.progress = epoch_mode, seed, progress
        # validation: the training view only (view 0 of a multi-view slot) unless told otherwise
        self.val_slots = dict(val_slots or {s: c if isinstance(c, str) else c[0] for s, c in slots.items()})
        self.val_frames = val_frames_per_episode
        self.cache = cache_features
        self.stat_frames = int(feature_stat_frames)  # training frames sampled for the feature statistics
        self.train_eps, self.val_eps = split_episodes(len(info.episodes), train_split, split_seed)
        self._setup_done = False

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
                        feats[cam] = feature_cache(self.info, cam, self.backbones[s], progress=self.progress)
        P = self.pose_slots
        self.train_store = EpisodeStore(self.info, self.train_eps, self.slots, self.chunk, feats, P)
        self.val_store = EpisodeStore(self.info, self.val_eps, self.val_slots, self.chunk, feats, P)
        self.norm.fit(self.train_store.raw_qpos, self.train_store.raw_actions)
        self._fit_feature_stats(feats)
        if self.epoch_mode == "episodes":
            self.steps_per_epoch = math.ceil(len(self.train_eps) / self.batch_size)
        self._setup_done = True

    @torch.no_grad()
    def _fit_feature_stats(self, feats: Mapping[str, np.ndarray]) -> None:
        """Per-channel mean/std of trunk features over (a sample of) training frames, per backbone."""
        done = set()
        for s in self.slots:
            bb = self.backbones[s]
            if id(bb) in done:
                continue
            done.add(id(bb))
            g = torch.Generator().manual_seed(0)
            fr = self.train_store.frames[s]
            if self.train_store.n_views[s] > 1:
                fr = fr.flatten(0, 1)  # every training view of a multi-view slot
            idx = torch.randperm(len(fr), generator=g)[: self.stat_frames]
            if self.train_store.kinds[s] == "trunk":
                x = fr[idx].float()
            else:
                imgs = fr[idx].float().div(255)
                x = torch.cat([bb.trunk_forward(imgs[i : i + 64]) for i in range(0, len(imgs), 64)])
            x = x.transpose(0, 1).reshape(x.shape[1], -1)
            bb.feat_mean.copy_(x.mean(1))
            bb.feat_std.copy_(x.std(1).clamp_min(1e-3))

    def kinds(self) -> dict[str, str]:
        return dict(self.train_store.kinds)

    def train_dataloader(self) -> DataLoader:
        ds = RandomFrames(
            self.train_store, self.norm, self.batch_size, self.steps_per_epoch, self.epoch_mode, self.seed
        )
        return DataLoader(ds, batch_size=None, num_workers=0)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(
            FixedFrames(self.val_store, self.norm, 64, self.val_frames), batch_size=None, num_workers=0
        )
