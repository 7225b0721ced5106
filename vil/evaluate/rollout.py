"""Closed-loop rollouts of a trained policy from fixed evaluation seeds.

Every method and viewpoint sees the same initial object poses (seeds 1000, 1001, ...). The
exocentric slot of the policy is fed the evaluation viewpoint's camera; wrist cameras are unchanged.
Chunk execution (the authors' sim protocol): query, execute the first `query_every` actions, re-query.
Temporal ensembling (ACT's option): query every step and average the overlapping predictions for the
current step with weights exp(-m·i), i = 0 the oldest. Frames are rendered only at query steps.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vil.evaluate.metrics import aggregate
from vil.sim import DT, AlohaEnv, CameraPath

__all__ = ["GripperFilter", "PolicyRunner", "run_episode", "evaluate_policy"]


class PolicyRunner:
    """Wraps policy + normaliser: raw observations in, raw action chunks out."""

    def __init__(self, policy, normalizer, slots: list[str], seed: int = 0):
        self.policy, self.norm, self.slots = policy, normalizer, slots
        self.generator = torch.Generator().manual_seed(seed)  # diffusion sampling noise, reproducible

    @torch.no_grad()
    def chunk(
        self,
        qpos: np.ndarray,
        frames: Mapping[str, np.ndarray],
        poses: Mapping[str, np.ndarray] | None = None,
    ) -> np.ndarray:
        obs = {s: torch.from_numpy(frames[s]).permute(2, 0, 1)[None].float().div_(255) for s in self.slots}
        for s, p in (poses or {}).items():  # camera-pose conditioning (vil.models.plucker)
            obs[f"{s}@pose"] = torch.as_tensor(p, dtype=torch.float32)[None]
        q = self.norm.norm_qpos(torch.as_tensor(qpos, dtype=torch.float32)[None])
        a = self.policy.control_chunk(obs, q, "image", generator=self.generator)
        return self.norm.unnorm_action(a)[0].numpy()


class GripperFilter:
    """Binarise gripper commands with hysteresis: open above `open_above`, close below `close_below`,
    otherwise keep the previous command (the authors' fix for Diffusion Policy's noisy grippers)."""

    def __init__(self, indices: list[int], close_below: float = 0.5, open_above: float = 0.7):
        self.idx, self.lo, self.hi = list(indices), close_below, open_above
        self.state: np.ndarray | None = None

    def reset(self) -> None:
        self.state = None

    def __call__(self, action: np.ndarray) -> np.ndarray:
        a = action.copy()
        g = a[self.idx]
        if self.state is None:
            self.state = (g > (self.lo + self.hi) / 2).astype(float)
        self.state = np.where(g > self.hi, 1.0, np.where(g < self.lo, 0.0, self.state))
        a[self.idx] = self.state
        return a


def run_episode(
    env: AlohaEnv,
    runner: PolicyRunner,
    seed: int,
    slot_to_camera: Mapping[str, str],
    max_steps: int,
    query_every: int,
    temporal_ensemble: bool = False,
    ensemble_m: float = 0.01,
    on_frame: Callable[[int, dict[str, np.ndarray]], None] | None = None,
    gripper_filter: GripperFilter | None = None,
    record_every: int | None = None,
    aligners: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """One closed-loop episode. Cameras are rendered at query steps only, unless `record_every` is set:
    then every `record_every`-th step is rendered too and handed to `on_frame` (videos; the policy
    still sees frames at query steps only). `aligners`: slot -> `vil.align.Aligner` applied to that
    slot's frame at every query (videos show the raw frames)."""
    t_start = time.perf_counter()
    obs = env.reset(seed=seed)
    cam_names = list(dict.fromkeys(slot_to_camera.values()))
    aligners = dict(aligners or {})
    for al in aligners.values():
        al.reset()
    if gripper_filter is not None:
        gripper_filter.reset()
    max_r, chunk, t_q, queries = 0, None, 0, 0
    K = None
    history: list[tuple[int, np.ndarray]] = []
    for t in range(max_steps):
        query = temporal_ensemble or t % query_every == 0
        recording = record_every is not None and t % record_every == 0
        if query or recording:
            cams = env.render(cam_names)
            frames = {s: cams[c] for s, c in slot_to_camera.items()}
            if on_frame is not None and (recording or record_every is None):
                on_frame(t, frames)
        if query:
            if aligners:
                frames = _align(env, aligners, slot_to_camera, frames, t)
            poses = None
            pose_slots = getattr(runner.policy.encoder, "pose_slots", [])
            if pose_slots:
                from vil.models.plucker import pose_vector

                poses = {s: pose_vector(*env.camera_pose(slot_to_camera[s])) for s in pose_slots}
            chunk = runner.chunk(obs["qpos"], frames, poses)
            K = len(chunk)
            t_q, queries = t, queries + 1
            if temporal_ensemble:
                history.append((t, chunk))
                history = [(tq, c) for tq, c in history if t - tq < K]
        if temporal_ensemble:
            preds = np.stack([c[t - tq] for tq, c in history])  # oldest first
            w = np.exp(-ensemble_m * np.arange(len(preds)))
            action = (w[:, None] * preds).sum(0) / w.sum()
        else:
            action = chunk[min(t - t_q, K - 1)]
        if gripper_filter is not None:
            action = gripper_filter(action)
        max_r = max(max_r, env.step(action))
        obs = env.observe()
        if max_r >= env.task.max_reward:
            break  # the outcome is decided: success is the episode's max reward reaching 4
    return {
        "seed": seed,
        "success": max_r >= env.task.max_reward,
        "max_reward": int(max_r),
        "steps": t + 1,
        "queries": queries,
        "wall_seconds": time.perf_counter() - t_start,
    }


def _align(env: AlohaEnv, aligners, slot_to_camera, frames, t: int) -> dict[str, np.ndarray]:
    out = dict(frames)
    need = [slot_to_camera[s] for s, al in aligners.items() if al.needs_classes]
    classes = env.segment(need, *frames[next(iter(aligners))].shape[:2]) if need else {}
    for s, al in aligners.items():
        aux = {"t": t * DT}
        if slot_to_camera[s] in classes:
            aux["classes"] = classes[slot_to_camera[s]]
        out[s] = al(frames[s], aux)
    return out


def evaluate_policy(
    policy,
    normalizer,
    run_cfg: dict[str, Any],
    viewpoint_name: str,
    viewpoint: CameraPath,
    n_trials: int = 20,
    seed: int = 1000,
    query_every: int | None = None,
    temporal_ensemble: bool = False,
    max_steps: int | None = None,
    progress: bool = True,
    on_frame: Callable[[int, int, dict[str, np.ndarray]], None] | None = None,
    videos: int = 0,
    video_dir: Path | None = None,
    video_stride: int = 2,
    record_every: int | None = None,
    appearance: str = "robot",
    preprocess: Mapping[str, Any] | None = None,
    ablate: list[str] | None = None,
) -> dict[str, Any]:
    """Roll out `n_trials` episodes (seeds seed, seed+1, ...) under one viewpoint; metrics dict.

    videos: the first `videos` trials are also written to `video_dir/trial<i>_seed<s>.mp4`, every
    `video_stride`-th step, the evaluated exocentric view beside the wrist views. `record_every`
    renders every that many steps in *all* trials without keeping the frames (the rendering-cost
    benchmark). `appearance`: how the arms look at evaluation (robot by default, whatever the
    training data looked like). `preprocess`: the alignment config applied at every query (default:
    the run's own `preprocess`). `ablate`: camera slots whose frozen features are replaced by their
    training mean for these trials (`ImageEncoder.set_ablation`)."""
    from vil.align import build_aligner, is_active

    data = run_cfg["data"]
    task = run_cfg["task"]
    slots = list(policy.encoder.cameras)
    exo = policy.encoder.exocentric
    slot_to_camera = {s: (viewpoint_name if s == exo else s) for s in slots}
    env = AlohaEnv(
        task["name"],
        viewpoints={viewpoint_name: viewpoint},
        height=data["height"],
        width=data["width"],
        shadows=data.get("shadows", False),
        multisample=data.get("multisample", 4),
        appearance=appearance,
    )
    pre = dict(preprocess if preprocess is not None else (run_cfg.get("preprocess") or {}))
    aligners = {}
    if is_active(pre):
        which = pre.get("cameras", "exocentric")
        aligners = {s: build_aligner(pre) for s in slots if which == "all" or s == exo}
    runner = PolicyRunner(policy, normalizer, slots, seed)
    before = sorted(policy.encoder.ablated)
    ablate = policy.encoder.set_ablation(ablate if ablate is not None else before)
    pcfg = run_cfg["policy"]
    query_every = int(query_every or pcfg.get("query_every") or 35)
    gf = None
    if pcfg.get("gripper_filter"):
        lo, hi = pcfg["gripper_filter"]
        gf = GripperFilter(run_cfg["dataset"]["action_spec"].get("gripper_indices", [6, 13]), lo, hi)
    T = int(max_steps or task.get("eval_len", env.task.eval_len))
    episodes = []
    t0 = time.perf_counter()
    from tqdm import tqdm

    order = ([exo] if exo else []) + [s for s in slots if s != exo]
    video_files = []
    for i in tqdm(range(n_trials), desc=f"eval {viewpoint_name}", disable=not progress, leave=False):
        clip: list[np.ndarray] = []
        rec = record_every
        if i < videos and video_dir is not None:
            rec = video_stride

            def cb(t, f, i=i, clip=clip):
                clip.append(np.concatenate([f[s] for s in order], axis=1))
                if on_frame:
                    on_frame(i, t, f)
        else:
            cb = (lambda t, f, i=i: on_frame(i, t, f)) if on_frame else None
        ep = run_episode(
            env,
            runner,
            seed + i,
            slot_to_camera,
            T,
            query_every,
            temporal_ensemble,
            on_frame=cb,
            gripper_filter=gf,
            record_every=rec,
            aligners=aligners,
        )
        episodes.append(ep)
        if clip:
            video_files.append(
                _write_video(Path(video_dir) / f"trial{i}_seed{seed + i}.mp4", clip, 50 / video_stride)
            )
    wall = time.perf_counter() - t0
    env.close()
    policy.encoder.set_ablation(before)
    return {
        "viewpoint": viewpoint_name,
        "viewpoint_path": viewpoint.describe(),
        "slot_to_camera": slot_to_camera,
        "protocol": {
            "seeds": [seed, seed + n_trials - 1],
            "max_steps": T,
            "query_every": query_every,
            "temporal_ensemble": temporal_ensemble,
            "gripper_filter": pcfg.get("gripper_filter"),
            **({"appearance": appearance} if appearance != "robot" else {}),
            **({"preprocess": pre.get("name")} if aligners else {}),
            **({"ablate": ablate} if ablate else {}),
        },
        **({"alignment": {s: al.summary() for s, al in aligners.items()}} if aligners else {}),
        "episodes": episodes,
        **aggregate(episodes),
        "wall_seconds": wall,
        "videos": video_files,
    }


def _write_video(path: Path, frames: list[np.ndarray], fps: float) -> str:
    """mp4 (H.264 through imageio-ffmpeg), written to a temporary name and renamed when complete."""
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.mp4")
    h, w = frames[0].shape[:2]
    pad_h, pad_w = (-h) % 16, (-w) % 16  # codec-friendly size without imageio's resize warning
    with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=1) as wr:
        for f in frames:
            wr.append_data(np.pad(f, ((0, pad_h), (0, pad_w), (0, 0))) if pad_h or pad_w else f)
    tmp.replace(path)
    return str(path)
