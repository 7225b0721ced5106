"""Policy benchmarks → experiments/bench/train.json

    python -m experiments.bench.train_bench      (part of `make bench`; ~5 minutes on 2 cores)

Figures: parameter counts per experiment (total / trainable at the quick preset); training samples/s
for `act` and `vil` at the quick and the paper model sizes, with cached trunk features and with live
backbones (ratio); chunk inference latency at batch 1 for `vil` at 480x640 and 96x128; Diffusion
Policy (`dp`) next to `act` in the same run: training samples/s (quick) and chunk latency at batch 1
(16 DDIM steps vs one ACT decoder pass). Synthetic
inputs of the real shapes: a training step costs the same whatever the pixels are.
All backbones random-init (no weights can be downloaded here).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch

OUT = Path(__file__).resolve().parent / "train.json"
EXPERIMENTS = ["act", "dp", "act_res18_res50", "act_res_vit", "act_all_swin", "vil", "act_ego_only"]
SECTIONS = ("precision", "parameters", "training", "latency", "dp", "table1_projection")


def _cfg(experiment: str, preset: str, *extra: str):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from vil.core.config import CONF_DIR, to_dict
    from vil.models.policy_io import encoder_config

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        # cost only: random-init backbones whatever the preset's weights (none can be downloaded here)
        ovr = [f"experiment={experiment}", f"preset={preset}", "weights=random", *extra]
        cfg = compose(config_name="train", overrides=ovr)
    r = to_dict(cfg)
    r["encoder_resolved"] = encoder_config(cfg)
    return r


def _policy(r):
    from vil.models.policy_io import build_policy

    return build_policy(r, 14, 14)[0]


def _batch(policy, B: int, K: int, hw: tuple[int, int], kind: str):
    obs = {}
    for c in policy.encoder.cameras:
        bb = policy.encoder.backbone_for(c)
        if kind == "image":
            obs[c] = torch.rand(B, 3, *hw)
        else:
            with torch.no_grad():
                f = bb.trunk_forward(torch.rand(1, 3, *hw))
            obs[c] = torch.randn(B, *f.shape[1:]).half().float()
    return {
        "qpos": torch.randn(B, 14),
        "actions": torch.randn(B, K, 14),
        "is_pad": torch.zeros(B, K, dtype=torch.bool),
        "obs": obs,
    }


def optimizer(policy) -> torch.optim.Optimizer:
    """The bench's AdamW over the policy's parameter groups (backbone at its own rate)."""
    from vil.models.lit import param_groups

    return torch.optim.AdamW(param_groups(policy, 1e-4, 1e-5))


def auto_precision() -> str:
    """What `trainer.precision: auto` picks on this machine's CPU (vil/core/runtime.py)."""
    from vil.core.runtime import precision_for

    return precision_for("auto", "cpu")[0]


def train_step(policy, opt, batch, kind, precision: str = "32-true") -> None:
    """One optimisation step of `policy` on `batch`, as training runs it at Lightning's `precision`
    (bf16-mixed / 16-mixed: CPU autocast; 32-true: none)."""
    dtype = {"bf16-mixed": torch.bfloat16, "16-mixed": torch.float16}.get(precision)
    with torch.autocast("cpu", dtype=dtype or torch.bfloat16, enabled=dtype is not None):
        loss = policy(batch, kind)["loss"]
    opt.zero_grad()
    loss.backward()
    opt.step()


def samples_per_s(policy, batch, kind: str, steps: int, precision: str) -> float:
    opt = optimizer(policy)
    policy.train()
    ts = []
    for i in range(steps + 1):
        t = time.perf_counter()
        train_step(policy, opt, batch, kind, precision)
        if i:  # first step warms up
            ts.append(time.perf_counter() - t)
    return len(batch["qpos"]) / statistics.median(ts)


def chunk_latency_ms(policy, hw: tuple[int, int], repeats: int) -> float:
    """Median wall time of one action chunk at batch 1 (live backbones), after one warm-up call."""
    obs = {c: torch.rand(1, 3, *hw) for c in policy.encoder.cameras}
    q = torch.randn(1, 14)
    policy.predict(obs, q)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        policy.predict(obs, q)
        ts.append(time.perf_counter() - t)
    return 1e3 * statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--only", nargs="*", choices=SECTIONS, default=list(SECTIONS))
    args = ap.parse_args()
    torch.set_num_threads(2)
    res: dict = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "threads": 2, "weights": "random-init"}
    if "precision" in args.only:
        res["precision"] = precision_figures(args.steps)
    if "parameters" in args.only:
        res["parameters"] = parameters()
    if "training" in args.only:
        res["training"] = training(args.steps)
    if "latency" in args.only:
        res["chunk_latency_ms_batch1"] = latency()
    if "dp" in args.only:
        res["dp_vs_act"] = dp_vs_act(args.steps)
    if "table1_projection" in args.only:
        res["table1_projection"] = table1_projection(args.steps)
    old = json.loads(args.out.read_text()) if args.out.exists() else {}
    old.update(res)
    tmp = args.out.with_suffix(".json.partial")
    tmp.write_text(json.dumps(old, indent=2))
    os.replace(tmp, args.out)


def precision_figures(steps: int, repeats: int = 3) -> dict:
    """`act` quick training samples/s (cached trunks, batch 32) at `auto` beside forced bf16-mixed and
    forced 32-true, alternated `repeats` times in one process; which one the rule picked, and why."""
    from vil.core.runtime import NATIVE_BF16_CPU_FLAGS, device_caps, precision_for

    caps = device_caps("cpu")
    auto, reason, _ = precision_for("auto", "cpu")
    r = _cfg("act", "quick", "freeze_backbones=true")
    p = _policy(r)
    B, K = int(r["trainer"]["batch_size"]), int(r["policy"]["chunk_size"])
    batch = _batch(p, B, K, (96, 128), "trunk")
    runs: dict[str, list[float]] = {"auto": [], "bf16-mixed": [], "32-true": []}
    for _ in range(repeats):
        for name in runs:
            runs[name].append(samples_per_s(p, batch, "trunk", steps, auto if name == "auto" else name))
    med = {k: statistics.median(v) for k, v in runs.items()}
    out = {
        "cpu_capability": caps.cpu_capability,
        "native_bf16_flags": sorted(f for f in caps.cpu_flags if f in NATIVE_BF16_CPU_FLAGS),
        "auto_picks": auto,
        "reason": reason,
        "what": f"act, quick preset, cached trunk features, batch {B}, {steps} steps x {repeats} repeats",
        "samples_per_s_median": med,
        "samples_per_s_runs": {k: [round(x, 2) for x in v] for k, v in runs.items()},
        "auto_over_bf16": med["auto"] / med["bf16-mixed"],
        "auto_over_fp32": med["auto"] / med["32-true"],
    }
    print("precision", {k: (round(v, 3) if isinstance(v, float) else v) for k, v in out.items()}, flush=True)
    return out


def table1_projection(steps: int) -> dict:
    """The quick Table I's wall time projected from this machine's figures: each experiment's cached
    training step at `auto` precision (measured here, now) x the preset's steps, plus its rollouts at
    eval.json's per-episode time (an untrained policy's full-length episode: an upper bound), for the
    14 cells of one seed; serial (one cell at 2 threads) and the parallel layout (two cells at one thread
    each, parallel.json's measured throughput ratio). Data set-up (feature caches, shared by every
    seed and experiment with the same backbone, built once) is not included."""
    here = Path(__file__).resolve().parent
    ev = json.loads((here / "eval.json").read_text())["median_episode_seconds"]["query_steps"]
    ratio = json.loads((here / "parallel.json").read_text())["parallel_over_serial_throughput"]["median"]
    prec = auto_precision()
    cells, total = {}, 0.0
    for e in EXPERIMENTS:
        r = _cfg(e, "quick", "freeze_backbones=true")
        p = _policy(r)
        B, K = int(r["trainer"]["batch_size"]), int(p.chunk_size)
        hw = (int(r["data"]["height"]), int(r["data"]["width"]))
        sps = samples_per_s(p, _batch(p, B, K, hw, "trunk"), "trunk", steps, prec)
        train_s = int(r["trainer"]["max_steps"]) * B / sps
        views = 1 if e == "act_ego_only" else 3
        eval_s = views * 20 * ev
        cells[e] = {"samples_per_s": sps, "train_s_per_cell": train_s, "eval_s_per_cell": eval_s}
        total += 2 * (train_s + eval_s)  # both tasks
    out = {
        "precision": prec,
        "cells": 14,
        "per_experiment": cells,
        "serial_hours": total / 3600,
        "parallel_hours": total / ratio / 3600,
        "parallel_over_serial_throughput": ratio,
        "three_seeds_parallel_hours": 3 * total / ratio / 3600,
        "excludes": "data collection and feature-cache set-up (built once per dataset and backbone)",
    }
    print("table1 projection (h)", round(out["serial_hours"], 2), round(out["parallel_hours"], 2), flush=True)
    return out


def parameters() -> dict:
    params = {}
    for e in EXPERIMENTS:
        p = _policy(_cfg(e, "quick"))
        params[e] = {
            "total": sum(x.numel() for x in p.parameters()),
            "trainable_quick": sum(x.numel() for x in p.parameters() if x.requires_grad),
        }
    return params


def training(steps: int) -> dict:
    train = {}
    settings = {"quick": (96, 128), "paper": (480, 640)}
    prec = auto_precision()
    for e in ("act", "vil"):
        for preset, hw in settings.items():
            r = _cfg(e, preset, "freeze_backbones=true")
            p = _policy(r)
            B, K = int(r["trainer"]["batch_size"]), int(r["policy"]["chunk_size"])
            row = {"batch": B, "image": list(hw), "hidden": r["policy"]["hidden"], "precision": prec}
            for kind, key in (("trunk", "cached"), ("image", "live")):
                b = B if (kind == "trunk" or preset == "quick") else 8
                batch = _batch(p, b, K, hw, kind)
                row[f"{key}_samples_per_s"] = samples_per_s(
                    p, batch, kind, steps if kind == "trunk" else 2, prec
                )
                row[f"{key}_batch"] = b
            row["cached_over_live"] = row["cached_samples_per_s"] / row["live_samples_per_s"]
            train[f"{e}/{preset}"] = row
            print(
                e, preset, {k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}, flush=True
            )
    return train


def latency() -> dict:
    lat = {}
    for hw in ((96, 128), (480, 640)):
        for preset, repeats in (("quick", 5), ("paper", 3)):
            p = _policy(_cfg("vil", preset)).eval()
            lat[f"vil_{preset}_model/{hw[0]}x{hw[1]}"] = chunk_latency_ms(p, hw, repeats)
    print(lat)
    return lat


def dp_vs_act(steps: int) -> dict:
    """Quick preset, same machine, same run: dp (U-Net, horizon 16 x stride 3) and act (chunk 100)."""
    out = {}
    for e in ("act", "dp"):
        r = _cfg(e, "quick", "freeze_backbones=true")
        p = _policy(r)
        hw = (int(r["data"]["height"]), int(r["data"]["width"]))
        B, K = int(r["trainer"]["batch_size"]), int(p.chunk_size)
        row = {"batch": B, "chunk_steps": K, "image": list(hw)}
        prec = auto_precision()
        row["precision"] = prec
        row["cached_samples_per_s"] = samples_per_s(p, _batch(p, B, K, hw, "trunk"), "trunk", steps, prec)
        row["live_samples_per_s"] = samples_per_s(p, _batch(p, B, K, hw, "image"), "image", 2, prec)
        p.eval()
        for res_hw in (hw, (480, 640)):
            row[f"chunk_latency_ms/{res_hw[0]}x{res_hw[1]}"] = chunk_latency_ms(p, res_hw, 5)
        if e == "dp":
            row["inference_steps"] = p.inference_steps
        out[e] = row
        print(e, {k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    for k in ("cached_samples_per_s", "live_samples_per_s"):
        out[f"dp_over_act/{k}"] = out["dp"][k] / out["act"][k]
    for k in [k for k in out["dp"] if k.startswith("chunk_latency")]:
        out[f"dp_over_act/{k}"] = out["dp"][k] / out["act"][k]
    return out


if __name__ == "__main__":
    main()
