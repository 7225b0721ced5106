"""Parallel, resumable, atomic collection of scripted demonstrations.
Every episode is recorded in a spawned worker process (each with its own MuJoCo/EGL context) and written
under a temporary name that is renamed only once complete, so a collection killed at any point (even by
SIGKILL) completes on rerun, skipping every finished episode and redoing the rest. `dataset.json` pins
what the folder holds: a rerun with other settings is refused rather than mixing two datasets. User
guide: docs/configs.md (Overrides)."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from vil.core.config import ensure_render_backend, to_dict
from vil.core.errors import ConfigError
from vil.core.io import atomic_write_json, read_json
from vil.core.validate import startup

from .episode import CODECS, EpisodeReader, is_complete, write_episode

__all__ = ["CollectSpec", "collect", "episode_path", "episodes_held"]


@dataclass
class CollectSpec:
    """What a scripted dataset contains (everything that changes its bytes)."""

    task: str
    cameras: list[str]
    viewpoints: dict[str, dict]  # exocentric camera name -> viewpoint config (incl. motion)
    num_episodes: int = 50
    seed_offset: int = 0
    height: int = 96
    width: int = 128
    episode_len: int = 400
    codec: str = "gzip"
    shadows: bool = False
    multisample: int = 4
    weld_torquescale: float = 20.0
    script: dict[str, Any] = field(default_factory=dict)
    appearance: str = "robot"  # how the arms look (vil.sim.env.APPEARANCES); gripper identical

    def identity(self) -> dict[str, Any]:
        """Fields that must match for a rerun to resume into the same folder (not num_episodes:
        asking for more episodes extends a dataset)."""
        d = asdict(self)
        d.pop("num_episodes")
        if d["appearance"] == "robot":
            d.pop("appearance")  # datasets recorded before looks existed keep their identity
        return d


def episode_path(out_dir: Path, i: int) -> Path:
    return Path(out_dir) / f"episode_{i}.hdf5"


def episodes_held(out_dir: Path) -> int:
    """How many episodes a dataset folder holds: the most of its manifest's count and 1 + the highest
    episode file index on disk (0 for a new folder)."""
    out = Path(out_dir)
    n = 0
    m = out / "manifest.json"
    if m.is_file():
        try:
            man = read_json(m)
            n = max(int(man.get("num_episodes", 0)), len(man.get("episodes") or []))
        except (ValueError, TypeError):
            pass
    for p in out.glob("episode_*.hdf5"):
        stem = p.stem.removeprefix("episode_")
        if stem.isdigit():
            n = max(n, int(stem) + 1)
    return n


# ------------------------------------------------------------------------------------------- worker
_W: dict[str, Any] = {}


def _init_worker(spec: CollectSpec, out_dir: str, parent_pid: int | None = None) -> None:
    if parent_pid is not None:  # a killed `vil.collect` takes its workers with it, at once
        from vil.core.runtime import die_with_parent

        die_with_parent(parent_pid)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from vil.sim import AlohaEnv
    from vil.sim.viewpoints import path_from_config

    vps = {name: path_from_config(cfg) for name, cfg in spec.viewpoints.items()}
    kw = dict(
        viewpoints=vps,
        height=spec.height,
        width=spec.width,
        shadows=spec.shadows,
        multisample=spec.multisample,
        appearance=spec.appearance,
    )
    _W["joint"] = AlohaEnv(spec.task, **kw)
    _W["ee"] = AlohaEnv(spec.task, control="ee", weld_torquescale=spec.weld_torquescale)
    _W["spec"], _W["out"] = spec, Path(out_dir)


def _record(i: int) -> dict[str, Any]:
    import mujoco

    from vil.sim.scripted import scripted_demo

    spec: CollectSpec = _W["spec"]
    env = _W["joint"]
    seed = spec.seed_offset + i
    t0 = time.perf_counter()
    demo = scripted_demo(env, _W["ee"], seed, spec.cameras, spec.episode_len, script_kwargs=spec.script)
    attrs = {
        "sim": True,
        "task": spec.task,
        "episode_index": i,
        "seed": seed,
        "success": demo.success,
        "max_reward": demo.max_reward,
        "ee_max_reward": demo.ee_max_reward,
        "object_pose": demo.object_pose,
        "cameras": {c: env.camera_params(c) for c in spec.cameras},
        "camera_paths": spec.viewpoints,
        "height": spec.height,
        "width": spec.width,
        "dt": 0.02,
        "mujoco_version": mujoco.__version__,
        "appearance": spec.appearance,
        "spec": {"action": ACTION_SPEC, "qpos": ACTION_SPEC},
    }
    write_episode(
        episode_path(_W["out"], i),
        qpos=demo.qpos,
        qvel=demo.qvel,
        action=demo.action,
        images=demo.images,
        env_state=demo.env_state,
        reward=demo.reward,
        attrs=attrs,
        codec=spec.codec,
    )
    return {
        "index": i,
        "seed": seed,
        "success": demo.success,
        "max_reward": demo.max_reward,
        "seconds": time.perf_counter() - t0,
    }


# The declared meaning of action / qpos vectors (readers must not assume 14).
ACTION_SPEC = {
    "kind": "joint_absolute",
    "dim": 14,
    "names": [
        f"{arm}_{j}"
        for arm in ("left", "right")
        for j in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")
    ],
    "gripper_indices": [6, 13],
    "gripper": "normalised, 0 = closed, 1 = open",
}


# ------------------------------------------------------------------------------------------- driver
def collect(
    spec: CollectSpec,
    out_dir: str | Path,
    workers: int = 2,
    config: dict[str, Any] | None = None,
    progress: bool = True,
    shrink: bool = False,
) -> dict[str, Any]:
    """Record `spec.num_episodes` episodes into `out_dir` (resuming); returns the manifest.

    A rerun never lists fewer episodes than the folder holds (on disk or in its manifest) unless
    `shrink` (data.shrink=true): then the manifest lists the first `num_episodes`, the files stay."""
    if spec.codec not in CODECS:
        raise ConfigError(f"unknown image codec {spec.codec!r}; valid codecs: {list(CODECS)}")
    if int(spec.num_episodes) < 1:
        raise ConfigError(f"data.num_episodes={spec.num_episodes} is out of range: valid values are >= 1")
    out = Path(out_dir)
    if not shrink:
        held = episodes_held(out)
        if held > spec.num_episodes:
            raise ConfigError(
                f"{out} holds {held} episodes (manifest.json / episode files) but data.num_episodes="
                f"{spec.num_episodes}: the manifest would list fewer episodes than exist. Ask for "
                f"data.num_episodes>={held}, or pass data.shrink=true to list only the first "
                f"{spec.num_episodes} (the files stay on disk)"
            )
    out.mkdir(parents=True, exist_ok=True)
    ident_path = out / "dataset.json"
    if ident_path.exists():
        old = read_json(ident_path, "delete it and rerun: it is written again from the settings")
        diff = {
            k: (old.get(k), v) for k, v in spec.identity().items() if old.get(k) != json.loads(json.dumps(v))
        }
        if diff:
            lines = "; ".join(f"{k}: folder has {a!r}, asked {b!r}" for k, (a, b) in diff.items())
            raise ConfigError(
                f"{out} holds a different dataset ({lines}); choose another data.name or folder"
            )
    else:
        atomic_write_json(ident_path, spec.identity())
    for stale in out.glob("*.partial-*"):
        stale.unlink()  # left by a killed writer; never carries a final name
    todo = [i for i in range(spec.num_episodes) if not is_complete(episode_path(out, i))]
    t0 = time.perf_counter()
    results = []
    if todo:
        results = _run(spec, out, todo, workers, progress)
    wall = time.perf_counter() - t0
    return write_manifest(spec, out, config, new=len(todo), wall=wall, results=results)


def _run(spec: CollectSpec, out: Path, todo: Sequence[int], workers: int, progress: bool) -> list[dict]:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    cols = [
        TextColumn(f"{spec.task} [{spec.height}x{spec.width}]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("success {task.fields[ok]}/{task.completed}"),
        TimeRemainingColumn(),
    ]
    results = []
    with Progress(*cols, disable=not progress) as bar:
        job = bar.add_task("collect", total=len(todo), ok=0)
        if workers <= 1:
            _init_worker(spec, str(out))
            it = map(_record, todo)
            pool = None
        else:
            pool = mp.get_context("spawn").Pool(
                min(workers, len(todo)), _init_worker, (spec, str(out), os.getpid())
            )
            it = pool.imap_unordered(_record, todo)
        try:
            ok = 0
            for r in it:
                results.append(r)
                ok += int(r["success"])
                bar.update(job, advance=1, ok=ok)
        finally:
            if pool is not None:
                pool.close()
                pool.join()
    return results


def write_manifest(
    spec: CollectSpec, out: Path, config: dict | None, new: int, wall: float, results: list[dict]
) -> dict[str, Any]:
    import mujoco

    episodes = []
    for i in range(spec.num_episodes):
        with EpisodeReader(episode_path(out, i)) as r:
            a = r.attrs
            episodes.append(
                {
                    "index": i,
                    "seed": int(a["seed"]),
                    "success": bool(a["success"]),
                    "max_reward": int(a["max_reward"]),
                    "file": episode_path(out, i).name,
                }
            )
    rate = float(np.mean([e["success"] for e in episodes])) if episodes else 0.0
    secs = [r["seconds"] for r in results]
    manifest = {
        "task": spec.task,
        "num_episodes": spec.num_episodes,
        "scripted_success_rate": rate,
        "success_definition": "fraction of recorded joint-space replays whose max reward reaches 4",
        "mujoco_version": mujoco.__version__,
        "spec": asdict(spec),
        "config": config,
        "action_spec": ACTION_SPEC,
        "episodes": episodes,
        "last_run": {
            "recorded": new,
            "wall_seconds": wall,
            "median_episode_seconds": float(np.median(secs)) if secs else None,
        },
    }
    atomic_write_json(out / "manifest.json", manifest)
    return manifest


# ------------------------------------------------------------------ from a composed collect config
def run_collect(cfg: DictConfig) -> dict[str, Any]:
    """Plain function behind the CLI: compose → validate → collect → manifest."""
    startup(cfg, "collect")
    ensure_render_backend()
    from vil.sim import get_task
    from vil.sim.viewpoints import path_from_config

    task = get_task(cfg.task.name)
    vp_cfg = to_dict(cfg.viewpoint)
    path_from_config(vp_cfg)  # validates the schema before any worker starts
    data = cfg.data
    exo = vp_cfg["name"]
    views = {exo: vp_cfg, **_training_views(cfg, vp_cfg)}
    extra = [c for c in data.extra_cameras if c not in views]
    cameras = [*cfg.task.egocentric, *views, *extra]
    spec = CollectSpec(
        task=task.name,
        cameras=list(cameras),
        viewpoints=views,
        num_episodes=int(data.num_episodes),
        seed_offset=int(data.seed_offset),
        height=int(data.height),
        width=int(data.width),
        episode_len=int(cfg.task.episode_len),
        codec=str(data.codec),
        shadows=bool(data.shadows),
        multisample=int(data.multisample),
        weld_torquescale=float(data.weld_torquescale),
        script=to_dict(data.script),
        appearance=str(data.get("appearance", "robot")),
    )
    _check_cameras(spec)
    manifest = collect(
        spec,
        Path(data.dir),
        workers=int(data.workers),
        config=to_dict(cfg),
        shrink=bool(data.get("shrink", False)),
    )
    print(
        f"{task.name}: {manifest['num_episodes']} episodes in {data.dir}, scripted success "
        f"{manifest['scripted_success_rate']:.1%} (MuJoCo {manifest['mujoco_version']})"
    )
    return manifest


def _training_views(cfg: DictConfig, vp_cfg: dict) -> dict[str, dict]:
    """Multi-view data: the extra exocentric training views, refused near a test view."""
    labels = list(cfg.data.get("train_views") or [])
    if not labels:
        return {}
    from vil.data.multiview import check_separation, extra_views

    views = extra_views(vp_cfg, labels)
    check_separation(
        {vp_cfg["name"]: vp_cfg, **views},
        list(cfg.data.get("test_views") or ["symmetric", "novel"]),
        float(cfg.data.get("min_test_separation_deg", 15.0)),
    )
    return views


def _check_cameras(spec) -> None:
    """Fail before spawning workers if a camera name is unknown or a viewpoint cannot see the table."""
    from vil.sim import AlohaEnv
    from vil.sim.viewpoints import path_from_config

    env = AlohaEnv(spec.task, viewpoints={n: path_from_config(c) for n, c in spec.viewpoints.items()})
    try:
        valid = set(env.cameras)
        for c in spec.cameras:
            if c not in valid:
                raise ValueError(f"unknown camera {c!r}; valid cameras: {sorted(valid)}")
    finally:
        env.close()
