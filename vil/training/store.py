"""The episode store and its samplers: what a training or validation batch is made of.
A sample is the configured cameras' inputs at t, qpos at t and actions t..t+K with a pad mask, qpos and
actions normalised. `EpisodeStore` holds a set of episodes' qpos and actions in RAM (small) and reads
each camera slot's uint8 frames or cached trunk features from disk per batch (vil.data.frames); a slot
with camera-pose conditioning also serves its camera's pose under `pose_key(slot)` (vil.models.plucker),
and an action spec with `frame: relative_to_current` is served as chunks relative to the current
end-effector pose (vil.hardware.actions). The samplers (`RandomFrames` for training, `FixedFrames` for
validation) draw every batch's (episode, t, view) indices in the main process and `Batches` gathers
them, in DataLoader workers or not, so the batches are the same for any worker count."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset, Sampler

from vil.data.dataset import DatasetInfo
from vil.data.episode import EpisodeReader
from vil.data.frames import FRAME_SOURCES, EpisodeRows, RowReader, SlotFrames, episode_starts, frame_cache
from vil.hardware.actions import pose_to_vec, vec_to_pose
from vil.models.normalizer import Normalizer
from vil.models.plucker import pose_key, pose_vector

__all__ = ["Batches", "EpisodeStore", "FixedFrames", "RandomFrames", "episode_camera_poses"]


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
        starts = episode_starts(info)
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
        cur = vec_to_pose(self.full_qpos[self.offsets[ep] + t][:, a:b])  # (B, 4, 4)
        rel = torch.linalg.inv(cur)[:, None] @ vec_to_pose(actions[..., a:b])
        actions[..., a:b] = pose_to_vec(rel)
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


def episode_camera_poses(reader: EpisodeReader, cam: str) -> np.ndarray:
    """(T, 13) pose vectors (vil.models.plucker) of camera `cam` at every step of a simulated episode:
    from its recorded camera path (moving cameras too), else its recorded static pose."""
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
