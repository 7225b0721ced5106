"""A LeRobot ACT trained by LeRobot on a vil export, then evaluated by vil under viewpoint shift
(experiments/lerobot/README.md): export -> lerobot-train -> python -m vil.eval (served) -> results/.

    python -m experiments.lerobot.act [--task transfer_cube] [--seed 0] [--n-trials 50]
    python -m experiments.lerobot.act --report-only

Every step resumes: the export is found done by vil.export; a training whose last checkpoint is at
the recipe's final step is skipped, an interrupted one resumes from its last checkpoint
(`lerobot-train --resume=true`); a condition already evaluated for the same checkpoint is skipped by
vil.eval. The recipe (RECIPE) is the README's pre-registered one; it is written into the results.
Runs with vil's interpreter; lerobot runs in `.venv-lerobot` (make lerobot-venv).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from vil.core.io import atomic_write_json, atomic_write_text
from vil.evaluate.metrics import wilson

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
VIEWS = ("same", "symmetric", "novel")
# The pre-registered recipe (README, Protocol): vil's quick ACT sizes, LeRobot's own code and trunks
# (random init), a budget this machine affords.
RECIPE: dict[str, Any] = {
    "policy.type": "act",
    "policy.pretrained_backbone_weights": None,
    "policy.dim_model": 256,
    "policy.dim_feedforward": 1024,
    "policy.n_encoder_layers": 4,
    "policy.n_decoder_layers": 1,
    "policy.chunk_size": 100,
    "policy.n_action_steps": 35,
    "policy.kl_weight": 10.0,
    "policy.optimizer_lr": 1.0e-4,
    "policy.optimizer_lr_backbone": 1.0e-5,
    "steps": 3000,
    "batch_size": 8,
    "save_freq": 500,
}
# Variants of RECIPE (experiments/recipe/, E3): `frozen` keeps the random-init trunk fixed (LeRobot's
# backbone param group at lr 0: AdamW then moves neither the weights nor, through weight decay, their size).
VARIANTS: dict[str, dict[str, Any]] = {"trained": {}, "frozen": {"policy.optimizer_lr_backbone": 0.0}}
CAMERAS = ("wrist", "left")  # vil's cameras of the quick data: egocentric wrist, exocentric `left`


def _flag(key: str, value: Any) -> str:
    return f"--{key}={'null' if value is None else value}"


def _export_root(task: str) -> Path:
    return ROOT / "data" / "lerobot" / task / "scripted_left_96x128-lossless"


def export(task: str) -> Path:
    """The task's quick data as a lossless LeRobotDataset (vil.export finds a finished one done)."""
    subprocess.run([sys.executable, "-m", "vil.export", "format=lerobot", f"task={task}", "progress=false"],
                   cwd=ROOT, check=True)  # fmt: skip
    return _export_root(task)


def _last_step(out: Path) -> int | None:
    last = out / "checkpoints" / "last"
    step = last.resolve().name if last.exists() else None
    return int(step) if step and step.isdigit() else None


def run_name(task: str, seed: int, variant: str = "trained") -> str:
    """The training and served folder name of a cell (the trained variant keeps the first cell's name)."""
    return f"lerobot_act{'' if variant == 'trained' else '_' + variant}_{task}_s{seed}"


def train(task: str, seed: int, python: Path, out: Path, dataset: Path, variant: str = "trained") -> Path:
    """lerobot-train with RECIPE (and `variant`'s changes) on `dataset` into `out`; the final
    checkpoint's pretrained_model."""
    steps = int(RECIPE["steps"])
    done = _last_step(out)
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    if done == steps:
        print(f"training: done before (step {done}), skipped")
        return ckpt
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    trainer = str(python.parent / "lerobot-train")
    if done is not None:  # interrupted: LeRobot resumes optimizer, scheduler and step from the checkpoint
        print(f"training: resuming from step {done} of {steps}")
        cmd = [trainer, f"--config_path={ckpt / 'train_config.json'}", "--resume=true"]
    else:
        if out.exists():  # a run that never reached its first checkpoint: nothing to keep
            import shutil

            shutil.rmtree(out)
        feats = {"observation.state": {"type": "STATE", "shape": [14]}}
        feats.update({f"observation.images.{c}": {"type": "VISUAL", "shape": [3, 96, 128]} for c in CAMERAS})
        cmd = [trainer, f"--dataset.repo_id=vil/{task}", f"--dataset.root={dataset}", "--policy.device=cpu",
               "--policy.push_to_hub=false", f"--policy.input_features={json.dumps(feats)}", f"--seed={seed}",
               "--num_workers=0", "--log_freq=50", "--wandb.enable=false", f"--output_dir={out}",
               *(_flag(k, v) for k, v in {**RECIPE, **VARIANTS[variant]}.items())]  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f"{out.name}.log", "a") as log:
        t0 = time.time()
        subprocess.run(cmd, cwd=ROOT, env=env, check=True, stdout=log, stderr=subprocess.STDOUT)
    print(f"training: {steps} steps in {time.time() - t0:.0f} s this sitting")
    return ckpt


def evaluate(ckpt: Path, name: str, n_trials: int) -> None:
    subprocess.run([sys.executable, "-m", "vil.eval", f"policy_server.checkpoint={ckpt}", f"policy_server.name={name}",
                    f"viewpoints=[{','.join(VIEWS)}]", f"n_trials={n_trials}", "threads=1"],
                   cwd=ROOT, check=True)  # fmt: skip


def _vil_act() -> dict[str, Any]:
    """vil's own ACT on the cube (Table I's archived quick cells), for the table's context row."""
    rows = json.loads((ROOT / "experiments/table1/results/quick/table1.json").read_text())["rows"]
    return {
        r["view"]: r
        for r in rows
        if r["method"] == "act" and r["task"] == "transfer_cube" and r["status"] == "ok"
    }


def vil_act_label(vil_act: dict[str, Any]) -> str:
    """The context row's name, with the training seeds the table pools for it."""
    seeds = sorted({s for r in vil_act.values() for s in r.get("seeds") or []})
    if not seeds:
        which = "no seeds"
    elif len(seeds) == 1:
        which = f"seed {seeds[0]}"
    elif seeds == list(range(seeds[0], seeds[-1] + 1)):
        which = f"seeds {seeds[0]}-{seeds[-1]}"
    else:  # not a run of seeds: each named
        which = "seeds " + ", ".join(map(str, seeds))
    return f"vil `act` (Table I, quick, {which})"


def collect(name: str, root: Path = ROOT, out: Path = HERE / "results") -> dict[str, Any] | None:
    """The served policy's measured conditions (live, under `root`), else the last report's archived
    record (`out`/viewpoints.json)."""
    base = root / "outputs" / "served" / name / "eval"
    live = {
        v: json.loads((base / v / "metrics.json").read_text())
        for v in VIEWS
        if (base / v / "metrics.json").is_file()
    }
    if live:
        return {
            v: {
                "successes": m["successes"],
                "n": m["n"],
                "outcomes": [bool(e["success"]) for e in m["episodes"]],
                "seeds": [e["seed"] for e in m["episodes"]],
                "stage_rates": m.get("stage_rates"),
                "wall_seconds": m.get("wall_seconds"),
            }  # fmt: skip
            for v, m in live.items()
        } | {"served": next(iter(live.values())).get("served")}
    old = out / "viewpoints.json"
    return json.loads(old.read_text())["cells"].get(name) if old.is_file() else None


def report(
    name: str, train_log: Path | None = None, root: Path = ROOT, out: Path = HERE / "results"
) -> dict | None:
    """`out`/viewpoints.{json,md,csv,png}: the LeRobot ACT per view with Wilson intervals, vil's ACT
    beside it, and the README's L0/L1 read by their bounds; returns the JSON record."""
    rec = collect(name, root, out)
    if rec is None:
        print(f"nothing measured for {name}")
        return None
    out.mkdir(parents=True, exist_ok=True)
    vil_act = _vil_act()
    same = rec.get("same")
    learned = same is not None and same["successes"] / same["n"] >= 0.5
    label = "LeRobot ACT" + (
        "" if learned or same is None else " (plumbing only: < 50 % on the training view)"
    )
    lines = ["# A LeRobot-trained ACT under vil's viewpoint shift (cube)", "",
             "| policy | " + " | ".join(VIEWS) + " |", "|---|" + "---|" * len(VIEWS)]  # fmt: skip
    csv = ["policy,view,successes,trials,rate,wilson_lo,wilson_hi"]
    cells = []
    for v in VIEWS:
        m = rec.get(v)
        if m is None:
            cells.append("not run")
            continue
        lo, hi = wilson(m["successes"], m["n"])
        cells.append(
            f"{100 * m['successes'] / m['n']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}] ({m['successes']}/{m['n']})"
        )
        csv.append(
            f"lerobot_act,{v},{m['successes']},{m['n']},{m['successes'] / m['n']:.4f},{lo:.4f},{hi:.4f}"
        )
    lines.append(f"| {label} | " + " | ".join(cells) + " |")
    vrow = [f"{r['mean']:.0f} [{r['wilson95'][0]:.0f}, {r['wilson95'][1]:.0f}] ({r['successes']}/{r['trials']})"
            if (r := vil_act.get(v)) else "n/a" for v in VIEWS]  # fmt: skip
    lines.append(f"| {vil_act_label(vil_act)} | " + " | ".join(vrow) + " |")
    shifted = [rec[v] for v in ("symmetric", "novel") if v in rec]
    verdict = None
    if learned and len(shifted) == 2:
        k, n = sum(m["successes"] for m in shifted), sum(m["n"] for m in shifted)
        rate = k / n
        verdict = {"L0": "supported", "shifted_successes": k, "shifted_trials": n, "shifted_rate": rate,
                   "L1": "supported" if rate <= 0.30 else "refuted" if rate >= 0.50 else "undecided"}  # fmt: skip
        lines += ["", f"L0 supported ({same['successes']}/{same['n']} on the training view). L1 (shifted views pooled "
                  f"≤ 30 %, refuted at ≥ 50 %): {100 * rate:.0f} % ({k}/{n}): **{verdict['L1']}**."]  # fmt: skip
    elif same is not None and not learned:
        verdict = {"L0": "not met", "L1": "not read"}
        lines += [
            "",
            f"L0 not met ({same['successes']}/{same['n']} on the training view): plumbing only; L1 not read.",
        ]
    ident = (rec.get("served") or {}).get("identity") or {}
    lines += ["", f"Evaluation seeds 1000-{999 + (same or {}).get('n', 50)}, final checkpoint (step {ident.get('step')}), "
              f"recipe: {json.dumps(RECIPE)}. Command: `python -m experiments.lerobot.act`."]  # fmt: skip
    atomic_write_text(out / "viewpoints.md", "\n".join(lines) + "\n")
    atomic_write_text(out / "viewpoints.csv", "\n".join(csv) + "\n")
    record = {"recipe": RECIPE, "verdict": verdict, "cells": {name: rec},
              "train_log": str(train_log.relative_to(root)) if train_log and train_log.is_relative_to(root) else None}  # fmt: skip
    atomic_write_json(out / "viewpoints.json", record)
    _plot(rec, vil_act, out / "viewpoints.png")
    print("\n".join(lines))
    return record


def _plot(rec: dict[str, Any], vil_act: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(6, 3.2))
    x = np.arange(len(VIEWS))
    for i, (lab, get) in enumerate([("LeRobot ACT", lambda v: rec.get(v) and (rec[v]["successes"], rec[v]["n"])),
                                    ("vil act (Table I)", lambda v: vil_act.get(v) and (vil_act[v]["successes"], vil_act[v]["trials"]))]):  # fmt: skip
        ks = [get(v) or (0, 0) for v in VIEWS]
        rates = [100 * k / n if n else np.nan for k, n in ks]
        err = np.array([[100 * (r / 100 - wilson(k, n)[0]), 100 * (wilson(k, n)[1] - r / 100)] if n else [0, 0]
                        for r, (k, n) in zip(rates, ks, strict=True)]).T  # fmt: skip
        ax.bar(
            x + (i - 0.5) * 0.38, rates, 0.38, yerr=np.clip(err, 0, None), capsize=3, label=lab
        )  # 0 at k = n
    ax.set_xticks(x, VIEWS)
    ax.set_ylabel("success % (Wilson 95 %)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    ax.set_title("transfer_cube: trained on `same`, camera moved")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="transfer_cube")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-trials", type=int, default=50)
    ap.add_argument("--python", type=Path, default=ROOT / ".venv-lerobot" / "bin" / "python")
    ap.add_argument(
        "--variant",
        choices=sorted(VARIANTS),
        default="trained",
        help="trained: the pre-registered recipe; frozen: its trunk at lr 0 (experiments/recipe/, E3)",
    )
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args(argv)
    name = run_name(args.task, args.seed, args.variant)
    out = ROOT / "outputs" / "lerobot_train" / name
    if not args.report_only:
        if not (args.python.parents[1] / ".installed").is_file():
            raise SystemExit(f"{args.python}: no LeRobot environment; build it with `make lerobot-venv`")
        ckpt = train(args.task, args.seed, args.python, out, export(args.task), args.variant)
        evaluate(ckpt, name, args.n_trials)
    if (args.seed, args.variant) == (
        0,
        "trained",
    ):  # this study's own cell; the others report in experiments/recipe/
        report(name, out.parent / f"{name}.log")


if __name__ == "__main__":
    main()
