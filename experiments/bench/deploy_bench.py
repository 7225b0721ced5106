"""Deployment-loop timing → experiments/bench/deploy.json

    python -m experiments.bench.deploy_bench [--threads N]   (part of `make bench`; ~1 min)

The real-world loop (vil.hardware.deploy: query every 0.5 s, chunk 30, actions executed at their
recorded timestamps, t_query + (i + 1) / fps) for handheld data recorded at 30 Hz, the RealSense rate:
LoopConfig(fps=30.0), so execute = query_period x fps = 15 actions per query, one per 33.3 ms frame
period. On the MuJoCo robot with an untrained `vil` policy of the quick size built for handheld data
(10-D relative actions, gripper-only state, random-init backbones; the arm executes "hold still"):
per-query policy latency (wall clock), at 96x128 and at the RealSense's 480x640, against the 0.5 s
query budget. Simulated time waits for the policy; on a real robot a query slower than the 33.3 ms
action period skips the actions whose time has passed (all 15 once it exceeds the 0.5 s period).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "deploy.json"
FPS = 30.0  # the handheld demonstrations' frame rate (RealSense colour stream; a run's: run_fps(run_dir))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--threads", type=int, default=2, help="torch threads (1 while other jobs share the cores)"
    )
    a = ap.parse_args()
    from vil.core.config import ensure_render_backend

    ensure_render_backend()
    import torch
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from vil.core.config import CONF_DIR, to_dict
    from vil.hardware.deploy import LoopConfig, MujocoRobot, run_loop
    from vil.hardware.recorder import HANDHELD_SPEC
    from vil.models.policy_io import build_policy, encoder_config

    torch.set_num_threads(a.threads)
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", ["experiment=vil", "task=handheld", "viewpoint=handheld_exo", "data=handheld",
                                "policy.chunk_size=30"])  # fmt: skip
    r = to_dict(cfg)
    r["encoder_resolved"] = encoder_config(cfg)
    policy, norm = build_policy(r, 1, 10)
    policy.eval()
    loop = LoopConfig(fps=FPS, duration=5.0)  # execute = query_period x fps (15)
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "policy": "vil quick size, untrained, random-init",
           "spec": HANDHELD_SPEC["kind"], "torch_threads": torch.get_num_threads(),
           "loop": {"fps": loop.fps, "query_period_s": loop.query_period, "chunk": loop.chunk,
                    "execute": loop.execute, "action_period_s": loop.action_dt,
                    "timing": "action i of a chunk due at t_query + (i + 1) / fps"}}  # fmt: skip
    from vil.hardware.actions import pose_to_vec

    hold = np.tile(np.r_[pose_to_vec(np.eye(4)), 1.0], (loop.chunk, 1))
    for hw in ((96, 128), (480, 640)):
        robot = MujocoRobot(cameras=("wrist", "left"), height=hw[0], width=hw[1])

        @torch.no_grad()
        def fn(obs):
            x = {"wrist": obs.images["wrist"], "exo": obs.images["left"]}
            x = {k: torch.from_numpy(v).permute(2, 0, 1)[None].float().div(255) for k, v in x.items()}
            policy.control_chunk(x, torch.zeros(1, 1), "image")  # timed; an untrained chunk is meaningless,
            return hold  # so the arm executes "hold still" (the identity relative pose, gripper open)

        t = time.perf_counter()
        log = run_loop(robot, fn, loop)
        wall = time.perf_counter() - t
        lat = [q["latency_s"] for q in log.queries]
        res[f"{hw[0]}x{hw[1]}"] = {
            "queries": len(lat),
            "median_policy_latency_s": statistics.median(lat),
            "max_policy_latency_s": max(lat),
            "fraction_of_query_budget": statistics.median(lat) / loop.query_period,
            "actions_commanded": len(log.commands),
            "actions_skipped": log.skipped,
            "loop_wall_s_for_5_sim_s": wall,
        }
        robot.close()
        print(hw, res[f"{hw[0]}x{hw[1]}"], flush=True)
    tmp = OUT.with_suffix(".json.partial")
    tmp.write_text(json.dumps(res, indent=2))
    os.replace(tmp, OUT)


if __name__ == "__main__":
    main()
