"""Evaluation benchmark → experiments/bench/eval.json

    python -m experiments.bench.eval_bench [--run <run dir>] [--episodes 3] [--batched-episodes 4]
                                           [--repeats 3] [--workers 1,2]     (part of `make bench`)

Figure 1: wall time of one evaluation episode when cameras are rendered only at query steps (what
vil.eval does) against rendering every step (what a naive loop or gym-aloha's wrapper does), same
policy, same seeds, same steps, measured alternately in one process; medians and their ratio.
Figure 2 (`batched`): episodes per minute of `evaluate_policy` run serially in this process
(workers=0) and with N env worker processes answered by one batched policy query per step
(workers=N, plus workers=max N queried row by row, `exact`), the same `--batched-episodes` seeds
each, modes alternated `--repeats` times; medians, worker start-up included. Outcomes (steps, max
reward) must agree across modes.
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


def _untrained(preset: str = "quick", experiment: str = "act"):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from vil.core.config import CONF_DIR, to_dict
    from vil.models.policy_io import build_policy, encoder_config
    from vil.sim import get_task

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"experiment={experiment}", f"preset={preset}"])
    r = to_dict(cfg)
    r["encoder_resolved"] = encoder_config(cfg)
    r["dataset"] = {"action_spec": {}, "state_dim": 14, "action_dim": 14}
    r["task"]["eval_len"] = get_task(r["task"]["name"]).eval_len
    import torch

    torch.manual_seed(0)  # the same random init in every run
    policy, norm = build_policy(r, 14, 14)
    return policy.eval(), norm.eval(), r


def main() -> None:
    from vil.core.config import ensure_render_backend

    ensure_render_backend()
    import torch

    from vil.sim.viewpoints import load_viewpoint, path_from_config

    ap = argparse.ArgumentParser()
    ap.add_argument("--run", default=None, help="a trained run folder (default: an untrained quick act)")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--batched-episodes", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", default="1,2", help="env worker counts to compare with the serial loop")
    ap.add_argument(
        "--batched-threads",
        type=int,
        default=1,
        help="torch threads of this process in figure 2 (1: with 2 cores, the env workers have the rest)",
    )
    ap.add_argument("--device", default=None, help="where the policy is queried (default: cuda if any)")
    ap.add_argument("--figures", default="render,batched", help="which figures to measure (others kept)")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args()
    torch.set_num_threads(2)
    if a.run:
        from vil.models.policy_io import load_policy

        policy, norm, run = load_policy(a.run)
    else:
        policy, norm, run = _untrained()
    vp = load_viewpoint("same")
    path = path_from_config(vp)
    figures = set(a.figures.split(","))
    res: dict = {}
    if "render" in figures:
        res.update(_render_cost(policy, norm, run, vp["name"], path, a))
    if "batched" in figures:
        res["batched"] = _batched(policy, norm, run, vp["name"], path, a)
    summary = {k: res[k] for k in ("median_episode_seconds", "every_step_over_query_steps") if k in res}
    if "batched" in res:
        summary["episodes_per_minute"] = res["batched"]["median_episodes_per_minute"]
    print(json.dumps(summary, indent=1))
    old = json.loads(a.out.read_text()) if a.out.exists() else {}
    old.update(res)
    tmp = a.out.with_suffix(".json.partial")
    tmp.write_text(json.dumps(old, indent=2))
    os.replace(tmp, a.out)


def _render_cost(policy, norm, run, vp_name, path, a) -> dict:
    """Figure 1: rendering at query steps only vs every step, alternated."""
    from vil.evaluate.protocol import EvalProtocol
    from vil.evaluate.rollout import evaluate_policy

    times: dict[str, list[float]] = {"query_steps": [], "every_step": []}
    steps: dict[str, list[int]] = {"query_steps": [], "every_step": []}
    for i in range(a.episodes):  # alternate, so machine noise hits both alike
        for key, every in (("query_steps", None), ("every_step", 1)):
            t = time.perf_counter()
            r = evaluate_policy(
                policy,
                norm,
                run,
                vp_name,
                path,
                EvalProtocol(n_trials=1, seed=1000 + i),
                progress=False,
                record_every=every,
                device=a.device,
            )
            times[key].append(time.perf_counter() - t)
            steps[key].append(r["episodes"][0]["steps"])
    assert steps["query_steps"] == steps["every_step"], steps
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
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


def _batched(policy, norm, run, vp_name, path, a) -> dict:
    """Episodes/min: serial loop vs N env workers + batched queries, same seeds, alternated."""
    import torch

    from vil.evaluate.protocol import EvalProtocol
    from vil.evaluate.rollout import evaluate_policy

    counts = [int(w) for w in str(a.workers).split(",") if w.strip()]
    modes = {"serial": {"workers": 0}}
    modes.update({f"workers{w}": {"workers": w} for w in counts})
    if counts:
        modes[f"workers{max(counts)}_exact"] = {"workers": max(counts), "exact": True}
    times: dict[str, list[float]] = {k: [] for k in modes}
    starts: dict[str, list[float]] = {k: [] for k in modes}
    outcomes: dict[str, list] = {}
    digests: dict[str, list] = {}
    device = None
    threads = torch.get_num_threads()
    torch.set_num_threads(a.batched_threads)
    load = [os.getloadavg()[0]]  # a shared machine: other jobs' load, for reading the figures
    for _ in range(a.repeats):
        for key, kw in modes.items():
            t = time.perf_counter()
            r = evaluate_policy(
                policy, norm, run, vp_name, path, EvalProtocol(n_trials=a.batched_episodes, seed=1000),
                progress=False, device=a.device, **kw,
            )  # fmt: skip
            times[key].append(time.perf_counter() - t)
            starts[key].append(r.get("worker_start_seconds", 0.0))
            outcomes[key] = [(e["steps"], e["max_reward"]) for e in r["episodes"]]
            digests[key] = [e["action_digest"] for e in r["episodes"]]
            device = r["device"]
    main_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    load.append(os.getloadavg()[0])
    same = all(o == outcomes["serial"] for o in outcomes.values())
    assert same, outcomes
    epm = {k: [60 * a.batched_episodes / t for t in v] for k, v in times.items()}
    med = {k: statistics.median(v) for k, v in epm.items()}
    after = {  # once the workers are up: what a long evaluation (20 trials per condition) sees
        k: statistics.median(
            60 * a.batched_episodes / (t - s) for t, s in zip(times[k], starts[k], strict=True)
        )
        for k in modes
    }
    return {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "policy": a.run or "untrained act, quick preset (random-init backbones)",
        "image": [run["data"]["height"], run["data"]["width"]],
        "episodes": a.batched_episodes,
        "repeats": a.repeats,
        "seeds": [1000, 1000 + a.batched_episodes - 1],
        "device": device,
        "cpu_cores": os.cpu_count(),
        "threads": {
            "main_process_torch": main_threads,
            "env_worker": "no torch imported; Mesa llvmpipe threads: "
            + os.environ.get("LP_NUM_THREADS", "default (one per core)"),
        },
        "load_average_1min_before_after": load,
        "steps_per_episode": [s for s, _ in outcomes["serial"]],
        "wall_seconds": times,
        "episodes_per_minute": epm,
        "median_episodes_per_minute": med,
        "speedup_over_serial": {k: v / med["serial"] for k, v in med.items()},
        "worker_start_seconds": starts,
        "median_episodes_per_minute_after_worker_start": after,
        "outcomes_equal_serial": same,
        "actions_bit_identical_to_serial": {k: d == digests["serial"] for k, d in digests.items()},
    }


if __name__ == "__main__":
    main()
