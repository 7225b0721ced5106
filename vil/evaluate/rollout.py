"""Closed-loop rollouts of a trained policy from fixed evaluation seeds.
Every method and view sees the same initial object poses (seeds 1000, 1001, ...), the exocentric slot
fed the evaluated viewpoint's camera, frames rendered only at query steps; chunk execution queries every
`query_every` steps, temporal ensembling (ACT's option) every step. Each episode's sampling noise comes
from a generator seeded with its seed, so a rollout does not depend on the episodes before it;
`evaluate_policy(workers=N)` steps N envs in worker processes with one query per step for all
(vil.evaluate.batched), the policy on `device`. Any policy is queried through one protocol, `Runner`
(`PolicyRunner` in this process, vil.evaluate.served's `ServedRunner`), rolled out by `evaluate_runner`.
User guide: docs/evaluation.md."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from vil.core.runtime import default_device, module_device
from vil.evaluate.closed_loop import GripperFilter, run_episode
from vil.evaluate.metrics import aggregate
from vil.evaluate.protocol import NOISE, EvalProtocol, ResolvedProtocol
from vil.sim import AlohaEnv, CameraPath

__all__ = [
    "GripperFilter",
    "NOISE",
    "Runner",
    "PolicyRunner",
    "policy_runner",
    "run_episode",
    "evaluate_policy",
    "evaluate_runner",
]


class Runner(Protocol):
    """What the rollouts ask for actions: raw observations in, raw action chunks out."""

    slots: list[str]  # the camera slots the policy takes
    exocentric: str | None  # the slot fed the evaluated viewpoint (None: egocentric cameras only)
    pose_slots: list[str]  # slots whose camera pose is fed too (vil.models.plucker)

    def reset(self, seed: int) -> None:
        """A new episode, of evaluation seed `seed`."""

    def chunk(self, qpos: np.ndarray, frames: Mapping[str, np.ndarray], poses=None) -> np.ndarray:
        """(K, A) raw actions for one observation: qpos (14,), frames {slot: (H, W, 3) uint8}."""

    def chunk_batch(self, qpos, frames, poses, generators, rowwise: bool = False) -> list[np.ndarray]:
        """`chunk` for B observations at once (the batched evaluator, workers > 0)."""


class PolicyRunner:
    """Wraps policy + normaliser: raw observations in, raw action chunks out.

    The policy is queried on `device` (default: where its parameters are); observations go there,
    actions come back as CPU numpy arrays. The normaliser stays where it is (the CPU). `generator`
    (Diffusion Policy's sampling noise, drawn on the CPU) is re-seeded by `reset(seed)` at the start
    of every episode (`run_episode`), so an episode's outcome depends only on its own seed."""

    def __init__(self, policy, normalizer, slots: list[str], seed: int = 0, device=None):
        self.policy, self.norm, self.slots = policy, normalizer, slots
        self.exocentric = policy.encoder.exocentric  # the slot fed the evaluated view (None: ego only)
        self.device = torch.device(device) if device is not None else module_device(policy)
        self.norm_device = module_device(normalizer)
        self.reset(seed)

    def reset(self, seed: int) -> None:
        self.generator = torch.Generator().manual_seed(int(seed))

    @property
    def pose_slots(self) -> list[str]:
        return list(getattr(self.policy.encoder, "pose_slots", []))

    def chunk(
        self,
        qpos: np.ndarray,
        frames: Mapping[str, np.ndarray],
        poses: Mapping[str, np.ndarray] | None = None,
    ) -> np.ndarray:
        return self.chunk_batch([qpos], [frames], [poses], [self.generator])[0]

    @torch.no_grad()
    def chunk_batch(
        self,
        qpos: Sequence[np.ndarray],
        frames: Sequence[Mapping[str, np.ndarray]],
        poses: Sequence[Mapping[str, np.ndarray] | None],
        generators: Sequence[torch.Generator],
        rowwise: bool = False,
    ) -> list[np.ndarray]:
        """One policy query for B observations; row i's sampling noise comes from `generators[i]`.
        `rowwise`: B batch-1 queries instead (bit-identical to `chunk`, whose numerics a batched
        matmul or convolution may differ from in the last bits)."""
        if rowwise and len(qpos) > 1:
            return [
                self.chunk_batch([q], [f], [p], [g])[0]
                for q, f, p, g in zip(qpos, frames, poses, generators, strict=True)
            ]
        dev = self.device
        obs = {
            s: torch.from_numpy(np.stack([f[s] for f in frames]))
            .to(dev)
            .permute(0, 3, 1, 2)
            .float()
            .div_(255)
            for s in self.slots
        }
        for s in poses[0] or {}:  # camera-pose conditioning (vil.models.plucker)
            obs[f"{s}@pose"] = torch.as_tensor(np.stack([p[s] for p in poses]), dtype=torch.float32).to(dev)
        q = torch.as_tensor(np.stack(qpos), dtype=torch.float32).to(self.norm_device)
        q = self.norm.norm_qpos(q).to(dev)
        a = self.policy.control_chunk(obs, q, "image", generator=list(generators))
        return list(self.norm.unnorm_action(a.to(self.norm_device)).cpu().numpy())


def evaluate_policy(
    policy,
    normalizer,
    run_cfg: dict[str, Any],
    viewpoint_name: str,
    viewpoint: CameraPath,
    protocol: EvalProtocol | None = None,
    *,
    video_dir: Path | None = None,
    on_frame: Callable[[int, int, dict[str, np.ndarray]], None] | None = None,
    record_every: int | None = None,
    preprocess: Mapping[str, Any] | None = None,
    workers: int = 0,
    device: str | torch.device | None = None,
    exact: bool = False,
    record_actions: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Roll out `protocol.n_trials` episodes (seeds seed, seed+1, ...) under one viewpoint; metrics dict.

    `protocol` (vil.evaluate.protocol.EvalProtocol, default: its defaults) says which trials, how
    long, how the policy is queried, how the arms look (`appearance`), which camera slots have their
    frozen features replaced by the training mean (`ablate`, `ImageEncoder.set_ablation`; empty: the
    policy's current ablation) and how many videos: the first `videos` trials are also written to
    `video_dir/trial<i>_seed<s>.mp4`, every `video_stride`-th step, the evaluated exocentric view
    beside the wrist views. `record_every` renders every that many steps in *all* trials without
    keeping the frames (the rendering-cost benchmark). `preprocess`: the alignment config applied at
    every query (default: the run's own `preprocess`).

    workers: 0 runs the episodes one after another in this process; N >= 1 steps N envs in N worker
    processes ('spawn'; each renders its own frames and runs the aligners and gripper filter) while
    this process holds the policy and answers every env waiting for a chunk with one batched query.
    Each episode samples from its own generator seeded with its seed, in both modes, so a seed's
    rollout does not depend on the other episodes. A batched query's numerics may differ from a
    batch-1 query's in the last float bits (CPU/GPU matmul and convolution kernels depend on the batch
    size); `exact=True` queries the batch row by row, so that every executed action is bit-identical
    to `workers=0`'s (`episodes[i]["action_digest"]`). `on_frame(i, t, frames)` is then called in this
    process, interleaved across episodes. `device`: where the policy is queried (default: cuda when
    available); rendering stays in the simulator's processes. `record_actions`: each episode record
    also keeps its executed actions (`actions`, (steps, A) numpy), for comparisons.

    The rollouts themselves are `evaluate_runner`'s, which any runner (a served policy's too) goes through."""
    protocol = protocol or EvalProtocol()
    with policy_runner(policy, normalizer, protocol.ablate, device, protocol.seed) as (runner, ablate):
        res = evaluate_runner(
            runner, run_cfg, viewpoint_name, viewpoint, protocol.resolve(run_cfg, ablate), video_dir=video_dir,
            on_frame=on_frame, record_every=record_every, preprocess=preprocess, workers=workers, exact=exact,
            record_actions=record_actions, progress=progress,
        )  # fmt: skip
    return {**res, "device": str(runner.device), **({"exact": True} if exact and workers else {})}


@contextlib.contextmanager
def policy_runner(
    policy, normalizer, ablate: Sequence[str] = (), device: str | torch.device | None = None, seed: int = 0
) -> Iterator[tuple[PolicyRunner, list[str]]]:
    """A vil policy as a `Runner`, and the camera slots whose features it has ablated: the policy on
    `device` (default: cuda when available) with `ablate` set (`ImageEncoder.set_ablation`, `exocentric`
    resolved; empty: the policy's current ablation). Its device and ablation are restored on the way out."""
    dev = torch.device(device if device is not None else default_device())
    home, before = module_device(policy), sorted(policy.encoder.ablated)
    try:
        policy.to(dev)
        resolved = policy.encoder.set_ablation(list(ablate) if ablate else before)
        yield PolicyRunner(policy, normalizer, list(policy.encoder.cameras), seed, device=dev), resolved
    finally:
        policy.encoder.set_ablation(before)
        policy.to(home)


def evaluate_runner(
    runner: Runner,
    run_cfg: Mapping[str, Any],
    viewpoint_name: str,
    viewpoint: CameraPath,
    resolved: ResolvedProtocol,
    *,
    video_dir: Path | None = None,
    on_frame: Callable[[int, int, dict[str, np.ndarray]], None] | None = None,
    record_every: int | None = None,
    preprocess: Mapping[str, Any] | None = None,
    workers: int = 0,
    exact: bool = False,
    record_actions: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """`evaluate_policy`'s rollouts for any `Runner` (`PolicyRunner`, `vil.evaluate.served.ServedRunner`;
    `chunk_batch` is asked with workers > 0 only).
    `run_cfg`: the run's config, or what of one the evaluator reads (task, data's image size and
    rendering, preprocess, policy's gripper filter); `resolved`: the protocol made concrete for it."""
    workers = int(workers)
    if workers < 0:
        raise ValueError(f"workers={workers}: 0 (serial, in this process) or the number of env processes")
    slots, exo = list(runner.slots), runner.exocentric
    slot_to_camera = {s: (viewpoint_name if s == exo else s) for s in slots}
    env_kwargs = _env_kwargs(run_cfg, viewpoint_name, viewpoint, resolved.appearance)
    pre = dict(preprocess if preprocess is not None else (run_cfg.get("preprocess") or {}))
    aligners = _aligners(pre, slots, exo)
    videos = _Videos(resolved.base, video_dir, [exo] if exo else [], slots, on_frame, record_every)
    if preprocess is not None:  # an alignment other than the run's own: named in the record
        resolved = replace(resolved, preprocess=str(pre.get("name", "none")) if aligners else "none")
    batch_info: dict[str, Any] = {}
    t0 = time.perf_counter()
    from tqdm import tqdm

    bar = tqdm(total=resolved.n_trials, desc=f"eval {viewpoint_name}", disable=not progress, leave=False)
    try:
        episode_kwargs = dict(
            slot_to_camera=slot_to_camera,
            max_steps=resolved.max_steps,
            query_every=resolved.query_every,
            temporal_ensemble=resolved.temporal_ensemble,
            gripper_filter=_gripper_filter(run_cfg),
            record_actions=record_actions,
            blind=list(resolved.blind),
        )
        done = lambda i: (videos.finished(i), bar.update())  # noqa: E731
        if workers == 0:
            episodes = _run_serial(runner, resolved.seeds, env_kwargs, episode_kwargs, aligners, videos, done)
        else:
            from vil.evaluate.batched import run_batched

            setup = {"preprocess": pre, "aligned_slots": list(aligners), "pose_slots": runner.pose_slots}
            episodes = run_batched(runner, min(workers, resolved.n_trials), resolved.seeds, env_kwargs,
                                   episode_kwargs, setup=setup, frame_cb=videos.frame_cb, finished=done,
                                   aligners=aligners, rowwise=exact, info=batch_info)  # fmt: skip
    finally:
        bar.close()
    return {
        "viewpoint": viewpoint_name,
        "viewpoint_path": viewpoint.describe(),
        "slot_to_camera": slot_to_camera,
        "protocol": resolved.record(),
        **({"alignment": {s: al.summary() for s, al in aligners.items()}} if aligners else {}),
        "episodes": episodes,
        **aggregate(episodes),
        "wall_seconds": time.perf_counter() - t0,
        "videos": videos.files,
        "workers": workers,
        **batch_info,
    }


def _env_kwargs(
    run_cfg: Mapping[str, Any], name: str, viewpoint: CameraPath, appearance: str
) -> dict[str, Any]:
    """The simulation a run is evaluated in: its task and image size, the evaluated camera added."""
    data = run_cfg["data"]
    return dict(
        task=run_cfg["task"]["name"],
        viewpoints={name: viewpoint},
        height=data["height"],
        width=data["width"],
        shadows=data.get("shadows", False),
        multisample=data.get("multisample", 4),
        appearance=appearance,
    )


def _aligners(pre: Mapping[str, Any], slots: Sequence[str], exo: str | None) -> dict[str, Any]:
    """One aligner per aligned slot (the exocentric one, or all with `cameras: all`) when active."""
    from vil.align import build_aligner, is_active

    if not is_active(pre):
        return {}
    which = pre.get("cameras", "exocentric")
    return {s: build_aligner(pre) for s in slots if which == "all" or s == exo}


def _gripper_filter(run_cfg: Mapping[str, Any]) -> GripperFilter | None:
    """The policy's gripper hysteresis (Diffusion Policy, as the authors ran it), else None."""
    pcfg = run_cfg["policy"]
    if not pcfg.get("gripper_filter"):
        return None
    lo, hi = pcfg["gripper_filter"]
    return GripperFilter(run_cfg["dataset"]["action_spec"].get("gripper_indices", [6, 13]), lo, hi)


def _run_serial(runner, seeds, env_kwargs, episode_kwargs, aligners, videos, done) -> list[dict[str, Any]]:
    """The episodes one after another in this process, in one simulation."""
    episodes = []
    with AlohaEnv(**env_kwargs) as env:
        for i, seed in enumerate(seeds):
            cb, rec = videos.frame_cb(i)
            episodes.append(
                run_episode(
                    env, runner, seed, on_frame=cb, record_every=rec, aligners=aligners, **episode_kwargs
                )
            )
            done(i)
    return episodes


class _Videos:
    """The first `protocol.videos` episodes' frames (the evaluated exocentric view first, then the
    wrists), written as mp4 when each episode ends; every episode's frames also go to `on_frame`."""

    def __init__(self, protocol: EvalProtocol, video_dir, first, slots, on_frame, record_every):
        self.protocol, self.dir, self.on_frame, self.record_every = (
            protocol,
            video_dir,
            on_frame,
            record_every,
        )
        self.order = list(first) + [s for s in slots if s not in first]
        self.clips: dict[int, list[np.ndarray]] = {}
        self._files: dict[int, str] = {}

    def frame_cb(self, i: int):
        """(on_frame of episode i, or None when its frames are not wanted; its record_every)."""
        on_frame = self.on_frame
        if i < self.protocol.videos and self.dir is not None:
            clip = self.clips.setdefault(i, [])

            def cb(t, f):
                clip.append(np.concatenate([f[s] for s in self.order], axis=1))
                if on_frame:
                    on_frame(i, t, f)

            return cb, self.protocol.video_stride
        return ((lambda t, f: on_frame(i, t, f)) if on_frame else None), self.record_every

    def finished(self, i: int) -> None:
        clip = self.clips.pop(i, None)
        if clip:
            p = self.protocol
            path = Path(self.dir) / f"trial{i}_seed{p.seed + i}.mp4"
            self._files[i] = _write_video(path, clip, 50 / p.video_stride)

    @property
    def files(self) -> list[str]:
        return [self._files[i] for i in sorted(self._files)]


def _write_video(path: Path, frames: list[np.ndarray], fps: float) -> str:
    """mp4 (H.264 through imageio-ffmpeg), written to a temporary name and renamed when complete."""
    import imageio.v2 as imageio

    from vil.core.io import atomic_path

    h, w = frames[0].shape[:2]
    pad_h, pad_w = (-h) % 16, (-w) % 16  # codec-friendly size without imageio's resize warning
    with (
        atomic_path(path) as tmp,
        imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=1) as wr,
    ):
        for f in frames:
            wr.append_data(np.pad(f, ((0, pad_h), (0, pad_w), (0, 0))) if pad_h or pad_w else f)
    return str(path)
