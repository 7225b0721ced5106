"""How to lay sweep cells out on this CPU → experiments/bench/parallel.json

    python -m experiments.bench.parallel_bench [--steps 30] [--repeats 3]   (part of `make bench`)

A sweep's cells can run one after another at every core's thread (Hydra's `basic` launcher,
`threads=<cores>`) or side by side at one thread each (`hydra/launcher=joblib
hydra.launcher.n_jobs=<cores> threads=1`). Which gives more training per hour depends on how well
one cell's PyTorch step uses several threads. This measures it on the step a quick cell really
runs: `act` at the quick preset (96x128, batch 32, the precision `auto` picks here) on cached frozen trunk features,
random-init backbones, synthetic batches (the step's cost does not depend on the values).

Layouts, alternated `--repeats` times in one run so the machine's drift hits both alike:
- `serial`: one process at `--cores` threads;
- `parallel`: `--cores` processes at one thread each, released together by a barrier once all have
  built their policy;
- `alone_one_thread`: one process at one thread, the rest of the CPU idle (does a cell gain from
  its second thread at all?).
Each worker reports the median step time and its loop's start and end; the layout's throughput is
all workers' samples over the time from the first start to the last end. Reported: medians over the
repeats, and the ratio parallel / serial of throughput (above 1: side by side trains more per hour).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "parallel.json"


def worker(threads: int, steps: int, sync_dir: Path, rank: int) -> dict:
    import torch

    from experiments.bench.train_bench import _batch, _cfg, _policy, auto_precision, optimizer, train_step

    torch.set_num_threads(threads)
    precision = auto_precision()
    r = _cfg("act", "quick", "freeze_backbones=true")
    policy = _policy(r)
    batch = _batch(
        policy, int(r["trainer"]["batch_size"]), int(r["policy"]["chunk_size"]), (96, 128), "trunk"
    )
    opt = optimizer(policy)
    policy.train()

    def step() -> None:
        train_step(policy, opt, batch, "trunk", precision)

    step()  # warm-up, before the barrier
    (sync_dir / f"ready-{rank}").touch()
    while not (sync_dir / "go").exists():
        time.sleep(0.01)
    t0, ts = time.time(), []
    for _ in range(steps):
        t = time.perf_counter()
        step()
        ts.append(time.perf_counter() - t)
    return {"start": t0, "end": time.time(), "median_step_s": statistics.median(ts),
            "batch": len(batch["qpos"]), "samples": steps * len(batch["qpos"])}  # fmt: skip


def layout(n_procs: int, threads: int, steps: int) -> dict:
    """`n_procs` workers at `threads` threads each, started together; their throughput."""
    with tempfile.TemporaryDirectory() as d:
        sync = Path(d)
        cmd = [sys.executable, "-m", "experiments.bench.parallel_bench", "--worker", str(threads),
               "--steps", str(steps), "--sync", str(sync)]  # fmt: skip
        procs = [
            subprocess.Popen([*cmd, "--rank", str(i)], stdout=subprocess.PIPE, text=True)
            for i in range(n_procs)
        ]
        while not all((sync / f"ready-{i}").exists() for i in range(n_procs)):
            if any(p.poll() not in (None, 0) for p in procs):
                raise RuntimeError("a bench worker failed before the barrier; run it alone to see why")
            time.sleep(0.05)
        (sync / "go").touch()
        outs = []
        for p in procs:
            out, _ = p.communicate()
            if p.returncode:
                raise RuntimeError(f"a bench worker exited with {p.returncode}")
            outs.append(json.loads(out.strip().splitlines()[-1]))
    span = max(o["end"] for o in outs) - min(o["start"] for o in outs)
    return {"processes": n_procs, "threads": threads, "throughput_samples_per_s": sum(o["samples"] for o in outs) / span,
            "per_process_samples_per_s": [o["batch"] / o["median_step_s"] for o in outs]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cores", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)  # internal: this process is a worker
    ap.add_argument("--sync", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--rank", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    from experiments.bench.train_bench import auto_precision

    if args.worker:
        print(json.dumps(worker(args.worker, args.steps, args.sync, args.rank)), flush=True)
        return
    layouts = {"serial": (1, args.cores), "parallel": (args.cores, 1), "alone_one_thread": (1, 1)}
    runs: dict[str, list[dict]] = {k: [] for k in layouts}
    for i in range(args.repeats):
        for name, (n, t) in layouts.items():
            runs[name].append(layout(n, t, args.steps))
            print(f"repeat {i + 1}/{args.repeats} {name}: {runs[name][-1]['throughput_samples_per_s']:.1f} samples/s", flush=True)  # fmt: skip
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "cores": args.cores, "steps": args.steps,
           "repeats": args.repeats, "what": "act, quick preset, cached trunk features, random-init",
           "precision": auto_precision()}  # fmt: skip
    for name, rs in runs.items():
        res[name] = {
            "processes": rs[0]["processes"],
            "threads_each": rs[0]["threads"],
            "throughput_samples_per_s_median": statistics.median(r["throughput_samples_per_s"] for r in rs),
            "per_process_samples_per_s_median": statistics.median(x for r in rs for x in r["per_process_samples_per_s"]),
            "throughput_runs": [round(r["throughput_samples_per_s"], 2) for r in rs],
        }  # fmt: skip
    ratios = [
        p["throughput_samples_per_s"] / s["throughput_samples_per_s"]
        for s, p in zip(runs["serial"], runs["parallel"], strict=True)
    ]
    res["parallel_over_serial_throughput"] = {
        "median": statistics.median(ratios),
        "runs": [round(x, 3) for x in ratios],
    }
    one = [a["throughput_samples_per_s"] / s["throughput_samples_per_s"]
           for s, a in zip(runs["serial"], runs["alone_one_thread"], strict=True)]  # fmt: skip
    res["alone_one_thread_over_serial_throughput"] = {
        "median": statistics.median(one),
        "runs": [round(x, 3) for x in one],
    }
    print(json.dumps(res, indent=2))
    tmp = args.out.with_suffix(".json.partial")
    tmp.write_text(json.dumps(res, indent=2))
    os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
