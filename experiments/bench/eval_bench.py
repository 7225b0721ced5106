"""Evaluation benchmark → experiments/bench/eval.json

    python -m experiments.bench.eval_bench [--run <run dir>] [--episodes 3]     (part of `make bench`)

Figure: wall time of one evaluation episode when cameras are rendered only at query steps (what
vil.eval does) against rendering every step (what a naive loop or gym-aloha's wrapper does), same
policy, same seeds, same steps, measured alternately in one process; medians and their ratio.
With `--run` the policy is a trained run folder; without, an untrained `act` at the quick preset
(random-init backbones), whose episodes never succeed and so always run their full 400 steps.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "eval.json"


def _untrained(preset: str = "quick"):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from vil.config import CONF_DIR, to_dict
    from vil.sim import get_task
    from vil.train import _encoder_cfg, build_policy

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["experiment=act", f"preset={preset}"])
    r = to_dict(cfg)
    r["encoder_resolved"] = _encoder_cfg(cfg)
    r["dataset"] = {"action_spec": {}, "state_dim": 14, "action_dim": 14}
    r["task"]["eval_len"] = get_task(r["task"]["name"]).eval_len
    policy, norm = build_policy(r, 14, 14)
    return policy.eval(), norm.eval(), r


def main() -> None:
    from vil.config import ensure_render_backend

    ensure_render_backend()
    import torch

    from vil.evaluate.rollout import evaluate_policy
    from vil.sim.gym_env import load_viewpoint
    from vil.sim.viewpoints import path_from_config

    ap = argparse.ArgumentParser()
    ap.add_argument("--run", default=None, help="a trained run folder (default: an untrained quick act)")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args()
    torch.set_num_threads(2)
    if a.run:
        from vil.train import load_policy

        policy, norm, run = load_policy(a.run)
    else:
        policy, norm, run = _untrained()
    vp = load_viewpoint("same")
    path = path_from_config(vp)
    times: dict[str, list[float]] = {"query_steps": [], "every_step": []}
    steps: dict[str, list[int]] = {"query_steps": [], "every_step": []}
    for i in range(a.episodes):  # alternate, so machine noise hits both alike
        for key, every in (("query_steps", None), ("every_step", 1)):
            t = time.perf_counter()
            r = evaluate_policy(
                policy,
                norm,
                run,
                vp["name"],
                path,
                n_trials=1,
                seed=1000 + i,
                progress=False,
                record_every=every,
            )
            times[key].append(time.perf_counter() - t)
            steps[key].append(r["episodes"][0]["steps"])
    assert steps["query_steps"] == steps["every_step"], steps
    med = {k: statistics.median(v) for k, v in times.items()}
    res = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "policy": a.run or "untrained act, quick preset (random-init backbones)",
        "image": [run["data"]["height"], run["data"]["width"]],
        "cameras": list(policy.encoder.cameras),
        "episodes": a.episodes,
        "steps_per_episode": steps["query_steps"],
        "episode_seconds": times,
        "median_episode_seconds": med,
        "every_step_over_query_steps": med["every_step"] / med["query_steps"],
    }
    print(
        json.dumps({k: res[k] for k in ("median_episode_seconds", "every_step_over_query_steps")}, indent=1)
    )
    old = json.loads(a.out.read_text()) if a.out.exists() else {}
    old.update(res)
    tmp = a.out.with_suffix(".json.partial")
    tmp.write_text(json.dumps(old, indent=2))
    os.replace(tmp, a.out)


if __name__ == "__main__":
    main()
