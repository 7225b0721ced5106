"""`python -m vil.eval run_dir=<run> viewpoints=[same,symmetric,novel]` → <run>/eval/<view>/metrics.json"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from vil.config import ensure_render_backend


def run_eval(cfg: DictConfig) -> dict[str, Any]:
    ensure_render_backend()
    import torch

    from vil.evaluate.rollout import evaluate_policy
    from vil.sim.gym_env import load_viewpoint
    from vil.sim.viewpoints import path_from_config
    from vil.train import load_policy

    torch.set_num_threads(int(cfg.threads))
    run_dir = Path(cfg.run_dir)
    policy, norm, run_cfg = load_policy(run_dir, str(cfg.checkpoint))
    results = {}
    for option in cfg.viewpoints:
        vp = load_viewpoint(str(option))
        res = evaluate_policy(
            policy,
            norm,
            run_cfg,
            vp["name"],
            path_from_config(vp),
            n_trials=int(cfg.n_trials),
            seed=int(cfg.seed),
            query_every=cfg.query_every,
            temporal_ensemble=bool(cfg.temporal_ensemble),
            max_steps=cfg.max_steps,
            progress=bool(cfg.progress),
        )
        res.update(
            {
                "viewpoint_option": str(option),
                "checkpoint": str(cfg.checkpoint),
                "run_dir": str(run_dir),
                "weights": run_cfg.get("weights"),
                "experiment": run_cfg.get("experiment_name"),
                "task": run_cfg["task"]["name"],
                "train_seed": run_cfg.get("seed"),
                "checkpoint_step": run_cfg.get(
                    "checkpoint_step", run_cfg["trainer"].get("max_steps_resolved")
                ),
            }
        )
        ck = str(cfg.checkpoint)
        out = run_dir / "eval" / str(option) if ck == "final" else run_dir / "eval" / ck / str(option)
        out.mkdir(parents=True, exist_ok=True)
        tmp = out / "metrics.json.partial"
        tmp.write_text(json.dumps(res, indent=2))
        os.replace(tmp, out / "metrics.json")
        print(
            f"{run_cfg.get('experiment_name')} {run_cfg['task']['name']} {option}: "
            f"{res['successes']}/{res['n']} success, stages {res['stage_rates']}"
        )
        results[str(option)] = res
    return results


@hydra.main(config_path="../conf", config_name="eval", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_eval(cfg)


if __name__ == "__main__":
    main()
