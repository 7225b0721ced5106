"""Simulation and collection benchmarks → experiments/bench/sim.json (+ a printed table).

    make bench                      # everything (about 6-8 minutes on 2 cores)
    python -m experiments.bench.sim_bench --skip gym_aloha --scripted-seeds 10

Figures: physics ms per control step; render ms per frame per camera at 120x160, 240x320, 480x640;
collection episodes/min with 1 and 2 workers; a 400-step episode in vil rendering 2 cameras every 35th
step against gym-aloha's own env loop (three 480x640 cameras every step), as a ratio, measured
interleaved in one run; scripted success over N seeds per task; dataset size at 480x640 x 3 cameras.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

OUT = Path(__file__).resolve().parent / "sim.json"


def _median_ms(fn, n: int) -> float:
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * statistics.median(ts)


def bench_physics(res: dict) -> None:
    from vil.sim import AlohaEnv

    out = {}
    for task in ("transfer_cube", "insertion"):
        env = AlohaEnv(task)
        obs = env.reset(seed=0)
        a = obs["qpos"]
        out[task] = _median_ms(lambda: env.step(a), 400)
        env.close()
    res["physics_ms_per_control_step"] = out


def bench_render(res: dict) -> None:
    from vil.sim import AlohaEnv

    out = {}
    for ms in (4, 0):
        env = AlohaEnv("transfer_cube", multisample=ms)
        env.reset(seed=0)
        for h, w in ((120, 160), (240, 320), (480, 640)):
            for cam in ("left", "wrist"):
                env.render([cam], h, w)  # warm-up (context + buffers)
                out[f"msaa{ms}/{h}x{w}/{cam}"] = _median_ms(
                    lambda c=cam, hh=h, ww=w: env.render([c], hh, ww), 30
                )
        env.close()
    res["render_ms_per_frame"] = out


def bench_collection(res: dict, n: int) -> None:
    from vil.data.demos import CollectSpec, collect
    from vil.sim.cameras import NAMED_VIEWPOINTS

    out = {}
    vp = {"left": {"name": "left", "position": NAMED_VIEWPOINTS["left"].position.tolist()}}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            spec = CollectSpec("transfer_cube", ["wrist", "left"], vp, num_episodes=n, height=96, width=128)
            t = time.perf_counter()
            collect(spec, d, workers=workers, progress=False)
            out[f"{workers}_workers"] = 60 * n / (time.perf_counter() - t)
    out["setting"] = f"transfer_cube, {n} episodes, wrist+left at 96x128, MSAA 4, including worker start-up"
    res["collection_episodes_per_min"] = out


def _vil_episode() -> float:
    from vil.sim import AlohaEnv

    env = AlohaEnv("transfer_cube", height=480, width=640)
    t = time.perf_counter()
    obs = env.reset(seed=0)
    for step in range(400):
        if step % 35 == 0:
            env.render(["wrist", "left"])
        env.step(obs["qpos"])
    dt = time.perf_counter() - t
    env.close()
    return dt


def _gym_aloha_episode() -> float:
    import gym_aloha  # noqa: F401
    import gymnasium as gym

    env = gym.make("gym_aloha/AlohaTransferCube-v0", obs_type="pixels_agent_pos", max_episode_steps=400)
    t = time.perf_counter()
    obs, _ = env.reset(seed=0)
    for _ in range(400):
        obs, *_ = env.step(obs["agent_pos"])
    dt = time.perf_counter() - t
    env.close()
    return dt


def bench_episode_vs_gym_aloha(res: dict, repeats: int) -> None:
    vil_t, ga_t = [], []
    for _ in range(repeats):  # interleaved so machine noise hits both alike
        vil_t.append(_vil_episode())
        ga_t.append(_gym_aloha_episode())
    v, g = statistics.median(vil_t), statistics.median(ga_t)
    res["episode_400_steps"] = {
        "vil_seconds": vil_t,
        "gym_aloha_seconds": ga_t,
        "vil_median_s": v,
        "gym_aloha_median_s": g,
        "speedup": g / v,
        "setting": "vil: 2 cameras (wrist, left) at 480x640 rendered every 35th step; gym-aloha: its env "
        "loop, which renders top/angle/front_close at 480x640 every step",
    }


def bench_scripted(res: dict, seeds: int) -> None:
    from vil.sim import AlohaEnv
    from vil.sim.scripted import scripted_demo

    out = {}
    for task in ("transfer_cube", "insertion"):
        j, e = AlohaEnv(task), AlohaEnv(task, control="ee")
        demos = [scripted_demo(j, e, s) for s in range(seeds)]
        out[task] = {
            "replay_success": float(np.mean([d.success for d in demos])),
            "ee_success": float(np.mean([d.ee_max_reward >= 4 for d in demos])),
            "max_reward_hist": np.bincount([d.max_reward for d in demos], minlength=5).tolist(),
            "seeds": f"0..{seeds - 1}",
        }
        j.close()
        e.close()
    res["scripted_success"] = out


def bench_dataset_size(res: dict) -> None:
    from vil.data.episode import write_episode
    from vil.sim import AlohaEnv
    from vil.sim.scripted import scripted_demo

    j, e = AlohaEnv("transfer_cube", height=480, width=640), AlohaEnv("transfer_cube", control="ee")
    d = scripted_demo(j, e, 0, cameras=["wrist", "left", "top"])
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for codec in ("gzip", "jpeg"):
            t = time.perf_counter()
            p = write_episode(
                Path(tmp) / f"{codec}.hdf5",
                qpos=d.qpos,
                qvel=d.qvel,
                action=d.action,
                images=d.images,
                attrs={},
                codec=codec,
            )
            mb = p.stat().st_size / 1e6
            out[codec] = {
                "episode_MB": mb,
                "50_episodes_GB": 50 * mb / 1e3,
                "write_s": time.perf_counter() - t,
            }
    out["raw_episode_MB"] = sum(v.nbytes for v in d.images.values()) / 1e6
    out["setting"] = "transfer_cube seed 0, 400 steps, wrist+left+top at 480x640, no shadows"
    res["dataset_size"] = out
    j.close()
    e.close()


BENCHES = ("physics", "render", "collection", "gym_aloha", "scripted", "dataset_size")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skip", nargs="*", default=[], choices=BENCHES)
    ap.add_argument("--collect-episodes", type=int, default=4)
    ap.add_argument("--episode-repeats", type=int, default=2)
    ap.add_argument("--scripted-seeds", type=int, default=50)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    import mujoco

    res: dict = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "gl": os.environ.get("MUJOCO_GL"),
        },
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    steps = {
        "physics": lambda: bench_physics(res),
        "render": lambda: bench_render(res),
        "collection": lambda: bench_collection(res, args.collect_episodes),
        "gym_aloha": lambda: bench_episode_vs_gym_aloha(res, args.episode_repeats),
        "scripted": lambda: bench_scripted(res, args.scripted_seeds),
        "dataset_size": lambda: bench_dataset_size(res),
    }
    from rich.console import Console

    con = Console()
    for name in BENCHES:
        if name in args.skip:
            continue
        with con.status(f"bench: {name}"):
            t = time.perf_counter()
            steps[name]()
        con.print(f"[green]✓[/] {name} ({time.perf_counter() - t:.0f} s)")
    old = json.loads(args.out.read_text()) if args.out.exists() else {}
    old.update(res)
    tmp = args.out.with_suffix(".json.partial")
    tmp.write_text(json.dumps(old, indent=2))
    os.replace(tmp, args.out)
    con.print_json(json.dumps(res))


if __name__ == "__main__":
    main()
