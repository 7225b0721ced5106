"""One closed-loop episode, and the env worker process of the batched evaluator.
`run_episode` steps and renders one `AlohaEnv` episode, runs the aligners and the gripper filter and
asks a runner for every action chunk; `env_worker` (started with 'spawn' by vil.evaluate.rollout) does
that in a worker process that imports no torch, asking the main process, which holds the policy, for
each chunk (`RemoteRunner`). The protocol, one `multiprocessing` Pipe per worker: the worker sends
("ready",), ("query", i, qpos, frames, poses) and then waits for ("chunk", array), ("frame", i, t,
frames) when the episode asked for frames, ("done", i, record), ("closed", aligner_stats) in answer to
("close",), and ("error", exception, traceback) before it exits; the main process sends ("episode", i,
seed, send_frames, record_every), ("chunk", array) and ("close",)."""

from __future__ import annotations

import hashlib
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from vil.sim import DT, AlohaEnv

__all__ = ["GripperFilter", "RemoteRunner", "env_worker", "run_episode"]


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
    runner,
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
    record_actions: bool = False,
    blind: Sequence[str] = (),
) -> dict[str, Any]:
    """One closed-loop episode. Cameras are rendered at query steps only, unless `record_every` is set:
    then every `record_every`-th step is rendered too and handed to `on_frame` (videos; the policy
    still sees frames at query steps only). `aligners`: slot -> `vil.align.Aligner` applied to that
    slot's frame at every query (videos show the raw frames).

    `runner`: `chunk(qpos, frames, poses) -> (K, A)` raw actions, `pose_slots`, and `reset(seed)`,
    called first so that the policy's sampling noise depends on this episode's seed only
    (`vil.evaluate.rollout.PolicyRunner`, or `RemoteRunner` in an env worker). The record's
    `action_digest` hashes the executed actions (float64 bytes): equal digests, equal rollouts;
    `record_actions` also keeps them (`actions`, (steps, A)). `blind`: slots whose frame at every query
    is the one their camera saw at the start of another episode (vil.evaluate.protocol, `blind`)."""
    t_start = time.perf_counter()
    if hasattr(runner, "reset"):
        runner.reset(seed)
    stale = _blind_frames(env, seed, blind, slot_to_camera)
    obs = env.reset(seed=seed)
    cam_names = list(dict.fromkeys(slot_to_camera.values()))
    aligners = dict(aligners or {})
    for al in aligners.values():
        al.reset()
    if gripper_filter is not None:
        gripper_filter.reset()
    pose_slots = list(getattr(runner, "pose_slots", None) or [])
    max_r, queries = 0, 0
    plan = _ChunkPlan(temporal_ensemble, ensemble_m)
    digest = hashlib.sha256()
    executed: list[np.ndarray] = []
    for t in range(max_steps):
        query = temporal_ensemble or t % query_every == 0
        recording = record_every is not None and t % record_every == 0
        if query or recording:
            cams = env.render(cam_names)
            frames = {s: cams[c] for s, c in slot_to_camera.items()}
            if on_frame is not None and (recording or record_every is None):
                on_frame(t, frames)
        if query:
            frames, poses = _policy_inputs(env, {**frames, **stale}, slot_to_camera, aligners, pose_slots, t)
            plan.add(t, runner.chunk(obs["qpos"], frames, poses))
            queries += 1
        action = plan.action(t)
        if gripper_filter is not None:
            action = gripper_filter(action)
        a64 = np.asarray(action, np.float64)
        digest.update(a64.tobytes())
        if record_actions:
            executed.append(a64)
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
        "action_digest": digest.hexdigest()[:16],
        **({"actions": np.stack(executed)} if record_actions else {}),
    }


def _blind_frames(env: AlohaEnv, seed: int, blind: Sequence[str], slot_to_camera) -> dict[str, np.ndarray]:
    """{slot: the frame its camera shows at the start of the episode of seed + BLIND_SEED_OFFSET}."""
    if not blind:
        return {}
    from vil.evaluate.protocol import BLIND_SEED_OFFSET

    env.reset(seed=seed + BLIND_SEED_OFFSET)
    cams = env.render(list(dict.fromkeys(slot_to_camera[s] for s in blind)))
    return {s: cams[slot_to_camera[s]].copy() for s in blind}


class _ChunkPlan:
    """The action of step t from the chunks queried so far: the newest chunk's row for that step
    (chunk execution; its last row once it runs out), or with temporal ensembling the exponentially
    weighted mean (weights exp(-m * i), i = 0 for the oldest) of every chunk that still covers t."""

    def __init__(self, temporal_ensemble: bool, ensemble_m: float):
        self.temporal, self.m = temporal_ensemble, ensemble_m
        self.chunk: np.ndarray | None = None
        self.t_q = 0
        self.history: list[tuple[int, np.ndarray]] = []

    def add(self, t: int, chunk: np.ndarray) -> None:
        self.chunk, self.t_q = chunk, t
        if self.temporal:
            self.history = [(tq, c) for tq, c in [*self.history, (t, chunk)] if t - tq < len(chunk)]

    def action(self, t: int) -> np.ndarray:
        if self.temporal:
            preds = np.stack([c[t - tq] for tq, c in self.history])  # oldest first
            w = np.exp(-self.m * np.arange(len(preds)))
            return (w[:, None] * preds).sum(0) / w.sum()
        return self.chunk[min(t - self.t_q, len(self.chunk) - 1)]


def _policy_inputs(env: AlohaEnv, frames, slot_to_camera, aligners, pose_slots, t: int):
    """(frames, poses) the policy is queried with at step t: each aligned slot's frame replaced by its
    aligner's output, and the Plücker pose of each slot the policy conditions on (None: none)."""
    if aligners:
        frames = _align(env, aligners, slot_to_camera, frames, t)
    if not pose_slots:
        return frames, None
    from vil.models.plucker import pose_vector

    return frames, {s: pose_vector(*env.camera_pose(slot_to_camera[s])) for s in pose_slots}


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


class RemoteRunner:
    """An env worker's stand-in for `PolicyRunner`: each chunk is asked of the main process."""

    def __init__(self, conn, episode: int, pose_slots: list[str]):
        self.conn, self.episode, self.pose_slots = conn, episode, list(pose_slots)

    def chunk(self, qpos, frames, poses=None) -> np.ndarray:
        self.conn.send(("query", self.episode, qpos, frames, poses))
        kind, chunk = self.conn.recv()
        if kind != "chunk":
            raise RuntimeError(f"env worker: expected a chunk from the main process, got {kind!r}")
        return chunk


def aligner_stats(aligners: Mapping[str, Any]) -> dict[str, dict[str, dict[str, float]]]:
    """The additive counters of each aligner (`stats`, `seconds`), to be summed across workers."""
    return {
        s: {k: dict(getattr(al, k)) for k in ("stats", "seconds") if isinstance(getattr(al, k, None), dict)}
        for s, al in aligners.items()
    }


def env_worker(conn, env_kwargs: dict[str, Any], episode_kwargs: dict[str, Any], setup: dict[str, Any]):
    """Entry point of an env worker process ('spawn' context): builds the env (and the aligners from
    `setup["preprocess"]` for `setup["aligned_slots"]`), then runs the episodes it is sent."""
    env = None
    if setup.get("parent_pid"):  # a killed evaluator takes its env workers with it
        from vil.core.runtime import die_with_parent

        die_with_parent(int(setup["parent_pid"]))
    try:
        env = AlohaEnv(**env_kwargs)
        aligners = {}
        if setup.get("aligned_slots"):
            from vil.align import build_aligner

            aligners = {s: build_aligner(setup["preprocess"]) for s in setup["aligned_slots"]}
        if setup.get("pose_slots"):
            import vil.models.plucker  # noqa: F401  (pose vectors; imports torch)
        if "torch" in sys.modules:  # pulled in by an aligner or plucker: one thread, main has the rest
            sys.modules["torch"].set_num_threads(1)
        conn.send(("ready",))
        while True:
            msg = conn.recv()
            if msg[0] == "close":
                conn.send(("closed", aligner_stats(aligners)))
                return
            _, i, seed, send_frames, record_every = msg
            on_frame = None
            if send_frames:

                def on_frame(t, frames, i=i):
                    conn.send(("frame", i, t, frames))

            ep = run_episode(
                env,
                RemoteRunner(conn, i, setup.get("pose_slots", [])),
                seed,
                on_frame=on_frame,
                record_every=record_every,
                aligners=aligners,
                **episode_kwargs,
            )
            conn.send(("done", i, ep))
    except BaseException as e:  # noqa: BLE001 - reported to the main process, which re-raises it
        try:
            conn.send(("error", e, traceback.format_exc()))
        except Exception:
            conn.send(("error", RuntimeError(repr(e)), traceback.format_exc()))
    finally:
        if env is not None:
            env.close()
