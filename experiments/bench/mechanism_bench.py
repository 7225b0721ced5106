"""Cost of each robustness mechanism (issue 8) on this CPU → experiments/bench/mechanism.json

    python -m experiments.bench.mechanism_bench [--steps 5] [--pretrain-steps 6]   (part of `make bench`)

Figures, all at the quick preset (96x128, random-init backbones, 2 threads; `hires` at its 192x256),
side by side in one run:
- training samples/s per mechanism with what it really trains on: cached frozen trunk features for
  `act`, `vil`, `plucker` (plus the ray projection), `view_stable`, `pretrain` and `multiview` (their
  policies are `act`'s; the difference is data), live frames through trainable trunks with the shift +
  colour-jitter augmentation for `augment`; and each one's ratio to `act`;
- inference latency of one query at batch 1 (median ms): the chunk, plus the per-query extra work
  the mechanism needs (the Plücker rays; for `view_stable` and `view_stable_objects` the segmentation
  render and the mask image, painted by the mechanism's own preprocess config);
- `python -m vil.pretrain`: wall time of the render stage per scene state and of one optimisation step,
  measured on a short run, and the full default run's wall time extrapolated from them (the
  extrapolation is labelled as such);
- `multiview`: the extra data cost is one more recorded camera stream per extra training view (the
  collection figures in sim.json), nothing at training or inference time;
- beside these short synthetic figures, what the robustness sweep's cells really cost where they have
  been trained (`--cells`, default outputs/sweeps/robustness_quick and then the robustness archive of
  cells trained on earlier machines: training samples/s, feature
  set-up and wall time per cell, from each cell's result.json) and the bench-to-cell ratio of each
  mechanism's samples/s. A 5-step median has read low against full runs; plan with the cells' figures
  where they exist.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from experiments.bench.train_bench import _batch, _cfg, _policy, samples_per_s
from experiments.robustness.report import ARCHIVE, DEFAULT_SWEEPS

OUT = Path(__file__).resolve().parent / "mechanism.json"
EXO = "left"  # the training view's exocentric camera
# name -> (experiment, overrides, what training consumes)
MECHANISMS = {
    "act (none)": ("act", [], "trunk"),
    "vil (none)": ("vil", [], "trunk"),
    "augment": ("act", ["mechanism=augment"], "image"),
    "plucker": ("act", ["mechanism=plucker"], "trunk"),
    "view_stable": ("act", ["mechanism=view_stable"], "trunk"),
    "view_stable_objects": ("act", ["mechanism=view_stable_objects"], "trunk"),
    "pretrain": ("act", ["mechanism=pretrain", "pretrain_weights=null"], "trunk"),
    "multiview": ("act", ["mechanism=multiview"], "trunk"),
    "hires": ("act", ["mechanism=hires"], "trunk"),  # R13's variable: 192x256, 6x8 tokens per camera
}


def _with_poses(policy, batch: dict, env) -> dict:
    """`batch` plus the exocentric camera's pose (`<slot>@pose`) where the policy is pose-conditioned."""
    from vil.models.plucker import pose_key, pose_vector

    slots = policy.encoder.pose_slots
    if not slots:
        return batch
    v = torch.from_numpy(pose_vector(*env.camera_pose(EXO)))
    B = len(batch["qpos"])
    return {**batch, "obs": {**batch["obs"], **{pose_key(s): v.expand(B, -1).clone() for s in slots}}}


def _augmented_samples_per_s(policy, batch, steps: int, augment: dict) -> float:
    """samples_per_s with the training-time augmentation applied to every live frame of the batch."""
    from vil.models.augment import ImageAugment

    aug = ImageAugment(**augment)
    t = time.perf_counter()
    for _ in range(max(steps, 1)):  # images only: the pose vectors and the state pass through
        obs = {k: aug(v) if v.dim() == 4 and v.shape[1] == 3 else v for k, v in batch["obs"].items()}
    aug_s = (time.perf_counter() - t) / max(steps, 1)
    per_sample = 1.0 / samples_per_s(policy, {**batch, "obs": obs}, "image", steps, True)
    return 1.0 / (per_sample + aug_s / len(batch["qpos"]))


def mechanisms(steps: int) -> dict:
    from vil.sim import AlohaEnv

    env = AlohaEnv("transfer_cube", height=96, width=128)  # the quick preset's size
    env.reset(seed=0)
    try:
        return _mechanisms(steps, env)
    finally:
        env.close()


def _mechanisms(steps: int, env) -> dict:
    out = {}
    for name, (exp, extra, kind) in MECHANISMS.items():
        r = _cfg(exp, "quick", *extra)
        p = _policy(r)
        hw = (int(r["data"]["height"]), int(r["data"]["width"]))
        B, K = int(r["trainer"]["batch_size"]), int(r["policy"]["chunk_size"])
        batch = _with_poses(p, _batch(p, B, K, hw, kind), env)
        if r["policy"].get("augment"):
            sps = _augmented_samples_per_s(p, batch, max(2, steps // 2), dict(r["policy"]["augment"]))
        else:
            sps = samples_per_s(p, batch, kind, steps, True)
        p.eval()
        row = {
            "trains_on": "live frames, trainable trunks"
            if kind == "image"
            else "cached frozen trunk features",
            "batch": B,
            "samples_per_s": sps,
            "trainable": sum(x.numel() for x in p.parameters() if x.requires_grad),
            "query_ms": _query_ms(p, hw, r.get("preprocess") or {}, env),
        }
        out[name] = row
        print(name, {k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    base = out["act (none)"]
    for row in out.values():
        row["samples_per_s_over_act"] = row["samples_per_s"] / base["samples_per_s"]
        row["query_ms_over_act"] = row["query_ms"] / base["query_ms"]
    return out


def _query_ms(policy, hw, preprocess: dict, env, repeats: int = 7) -> float:
    """One query at batch 1: the chunk plus the mechanism's own per-query work (live trunks)."""
    from vil.align.pipeline import build_aligner

    mask = build_aligner(preprocess) if preprocess.get("kind") == "masks" else None

    def query():
        obs = {c: torch.rand(1, 3, *hw) for c in policy.encoder.cameras}
        if mask is not None:  # the segmentation render of the exocentric camera, as a mask image
            img = mask(None, {"classes": env.segment([EXO])[EXO]})
            obs[EXO] = torch.from_numpy(img).permute(2, 0, 1)[None].float() / 255
        batch = _with_poses(policy, {"qpos": torch.randn(1, 14), "obs": obs}, env)
        policy.predict(batch["obs"], batch["qpos"])

    return _median_ms(query, repeats)


def _median_ms(fn, repeats: int) -> float:
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * statistics.median(ts)


def pretraining(steps: int) -> dict:
    """A short `vil.pretrain` run through its real entry point; the full default run extrapolated."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from vil.core.config import CONF_DIR
    from vil.training.trunk_pretraining import pretrain

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        full = compose(config_name="pretrain")
    with tempfile.TemporaryDirectory() as d:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(
                config_name="pretrain",
                overrides=[
                    f"out={d}/bench.pt",
                    "render.episodes=4",  # 80 states: a full batch of 64
                    f"pretrain.steps={steps}",
                    "pretrain.warmup=1",
                    "progress=false",
                ],
            )
        GlobalHydra.instance().clear()
        rep = pretrain(cfg)
    states = int(rep["renders"]["states"])
    render_per_state = rep["renders"]["seconds"] / states
    step_s = rep["train_seconds"] / steps
    full_states = int(full.render.episodes) * (400 // int(full.render.every))
    est = render_per_state * full_states + step_s * int(full.pretrain.steps)
    return {
        "measured": {
            "episodes": 4,
            "states": states,
            "steps": steps,
            "batch": min(int(cfg.pretrain.batch), states),
            "render_seconds": rep["renders"]["seconds"],
            "train_seconds": rep["train_seconds"],
        },  # fmt: skip
        "render_seconds_per_state": render_per_state,
        "seconds_per_step": step_s,
        "full_default_run": {
            "episodes": int(full.render.episodes),
            "states": full_states,
            "steps": int(full.pretrain.steps),
            "estimated_hours": est / 3600,
            "note": "extrapolated from the measured per-state render and per-step times",
        },
    }


def _name_of(method: str) -> str:
    """The bench's row name of a table method (`act` -> `act (none)`, `act+plucker` -> `plucker`)."""
    return f"{method} (none)" if "+" not in method else method.split("+", 1)[1]


def measured_in_cells(sweeps: Sequence[Path], bench: dict) -> dict:
    """The cells' own training figures (vil.report.pooled.cell_costs) for the cube, each
    with the ratio of this run's synthetic samples/s to the cells' median. `sweeps`: sweep folders or
    table JSONs (the robustness archive), merged as the report merges them; missing ones are skipped."""
    from vil.report.pooled import cell_costs
    from vil.table import load_cells

    found = [Path(d) for d in sweeps if Path(d).exists()]
    if not found:
        return {
            "note": f"no trained cells in {[str(d) for d in sweeps]}: run the robustness sweep to measure them"
        }
    out = {}
    for key, row in cell_costs(load_cells(found)).items():
        task, method = key.split("/", 1)
        if task != "transfer_cube":
            continue
        b = bench.get(_name_of(method))
        if b is not None:
            row = {**row, "bench_over_cells": b["samples_per_s"] / row["samples_per_s"]["median"]}
        out[_name_of(method)] = row
    return {"sweeps": [d.name for d in found], "task": "transfer_cube", "mechanisms": out}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--pretrain-steps", type=int, default=6)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--cells", type=Path, nargs="*", default=[Path(DEFAULT_SWEEPS[0]), ARCHIVE],
                    help="the robustness sweep(s) or archived table JSONs whose trained cells are reported "
                         "beside the bench (default: this machine's sweep, then the archive)")  # fmt: skip
    ap.add_argument("--cells-only", action="store_true",
                    help="refresh only the cells' section of an existing --out (the synthetic figures keep their date)")  # fmt: skip
    args = ap.parse_args()
    if args.cells_only:
        if not args.out.exists():
            raise FileNotFoundError(
                f"--cells-only refreshes {args.out}, which does not exist: run the full bench"
            )
        res = json.loads(args.out.read_text())
        res["measured_in_cells"] = measured_in_cells(args.cells, res["mechanisms"])
        res["measured_in_cells"]["date"] = time.strftime("%Y-%m-%d %H:%M:%S")
        _write(res, args.out)
        return
    torch.set_num_threads(2)
    res = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "threads": 2,
        "weights": "random-init",
        "preset": "quick",
        "mechanisms": mechanisms(args.steps),
        "pretrain": pretraining(args.pretrain_steps),
    }
    res["measured_in_cells"] = measured_in_cells(args.cells, res["mechanisms"])
    res["measured_in_cells"]["date"] = res["date"]
    for name, row in res["measured_in_cells"].get("mechanisms", {}).items():
        print(f"{name}: cells {row['samples_per_s']['median']:.1f} samples/s (n={row['cells']}), "
              f"bench/cells {row.get('bench_over_cells', float('nan')):.2f}", flush=True)  # fmt: skip
    print(json.dumps(res["pretrain"], indent=1))
    _write(res, args.out)


def _write(res: dict, out: Path) -> None:
    tmp = out.with_suffix(".json.partial")
    tmp.write_text(json.dumps(res, indent=2))
    os.replace(tmp, out)


if __name__ == "__main__":
    main()
