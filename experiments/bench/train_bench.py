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
SECTIONS = ("parameters", "training", "latency", "dp")


def _cfg(experiment: str, preset: str, *extra: str):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from vil.config import CONF_DIR, to_dict
    from vil.train import _encoder_cfg

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"experiment={experiment}", f"preset={preset}", *extra])
    r = to_dict(cfg)
    r["encoder_resolved"] = _encoder_cfg(cfg)
    return r


def _policy(r):
    from vil.train import build_policy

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


def train_step(policy, opt, batch, kind, bf16: bool) -> None:
    """One optimisation step of `policy` on `batch`, as training runs it (bf16 autocast on the CPU)."""
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        loss = policy(batch, kind)["loss"]
    opt.zero_grad()
    loss.backward()
    opt.step()


def samples_per_s(policy, batch, kind: str, steps: int, bf16: bool) -> float:
    opt = optimizer(policy)
    policy.train()
    ts = []
    for i in range(steps + 1):
        t = time.perf_counter()
        train_step(policy, opt, batch, kind, bf16)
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
    if "parameters" in args.only:
        res["parameters"] = parameters()
    if "training" in args.only:
        res["training"] = training(args.steps)
    if "latency" in args.only:
        res["chunk_latency_ms_batch1"] = latency()
    if "dp" in args.only:
        res["dp_vs_act"] = dp_vs_act(args.steps)
    old = json.loads(args.out.read_text()) if args.out.exists() else {}
    old.update(res)
    tmp = args.out.with_suffix(".json.partial")
    tmp.write_text(json.dumps(old, indent=2))
    os.replace(tmp, args.out)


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
    settings = {"quick": ((96, 128), True), "paper": ((480, 640), True)}
    for e in ("act", "vil"):
        for preset, (hw, bf16) in settings.items():
            r = _cfg(e, preset, "freeze_backbones=true")
            p = _policy(r)
            B, K = int(r["trainer"]["batch_size"]), int(r["policy"]["chunk_size"])
            row = {"batch": B, "image": list(hw), "hidden": r["policy"]["hidden"], "bf16": bf16}
            for kind, key in (("trunk", "cached"), ("image", "live")):
                b = B if (kind == "trunk" or preset == "quick") else 8
                batch = _batch(p, b, K, hw, kind)
                row[f"{key}_samples_per_s"] = samples_per_s(
                    p, batch, kind, steps if kind == "trunk" else 2, bf16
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
        row["cached_samples_per_s"] = samples_per_s(p, _batch(p, B, K, hw, "trunk"), "trunk", steps, True)
        row["live_samples_per_s"] = samples_per_s(p, _batch(p, B, K, hw, "image"), "image", 2, True)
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
