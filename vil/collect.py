"""`python -m vil.collect task=transfer_cube [viewpoint=same] [preset=quick] [data.num_episodes=50]`

Records scripted demonstrations into `data.dir` (resumable; see vil.data.collect).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from vil.config import ensure_render_backend, to_dict
from vil.errors import hydra_entry
from vil.validate import startup


def run_collect(cfg: DictConfig) -> dict[str, Any]:
    """Plain function behind the CLI: compose → validate → collect → manifest."""
    startup(cfg, "collect")
    ensure_render_backend()
    from vil.data.collect import CollectSpec, collect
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


@hydra_entry("collect")
def main(cfg: DictConfig) -> None:
    run_collect(cfg)


if __name__ == "__main__":
    main()
