"""Success against training steps for runs whose checkpoints were evaluated (`vil.eval checkpoint=<name>`).

    python -m experiments.quick_steps.curve outputs/train/act/transfer_cube/seed0 [more run dirs] --view same

Reads <run>/eval/<checkpoint>/<view>/metrics.json for every checkpoint (and <run>/eval/<view> for the
final policy), takes each checkpoint's global step from the checkpoint file, and writes
experiments/quick_steps/results/curve.{png,md} with Wilson 95 % intervals.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent


def points(run: Path, view: str) -> list[tuple[int, int, int, float, float]]:
    import torch

    out = {}
    for m in sorted((run / "eval").glob(f"*/{view}/metrics.json")) + [run / "eval" / view / "metrics.json"]:
        if not m.exists():
            continue
        d = json.loads(m.read_text())
        ck = d.get("checkpoint", "final")
        step = d.get("checkpoint_step")
        if step is None and ck != "final":
            step = int(
                torch.load(run / "checkpoints" / f"{ck}.ckpt", map_location="cpu", weights_only=False)[
                    "global_step"
                ]
            )
        if step is None:
            step = json.loads((run / "metrics.json").read_text())["global_step"]
        out[int(step)] = (int(step), d["successes"], d["n"], *d["wilson95"])
    return [out[k] for k in sorted(out)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--view", default="same")
    ap.add_argument(
        "--out", type=Path, default=HERE / "results" / "curve", help="path stem of the .png and .md"
    )
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    lines = [
        f"# Success vs training steps ({args.view} view, evaluation seeds 1000-1019)",
        "",
        "| run | step | success | Wilson 95 % |",
        "|---|---|---|---|",
    ]
    for run in args.runs:
        pts = points(run, args.view)
        if not pts:
            continue
        label = "/".join(run.parts[-3:])
        xs = [p[0] for p in pts]
        ys = [p[1] / p[2] for p in pts]
        lo = [y - p[3] for y, p in zip(ys, pts, strict=True)]
        hi = [p[4] - y for y, p in zip(ys, pts, strict=True)]
        ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=label)
        lines += [f"| {label} | {p[0]} | {p[1]}/{p[2]} | [{p[3]:.2f}, {p[4]:.2f}] |" for p in pts]
    ax.set_xlabel("optimiser steps (batch 32)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("quick preset, random-init frozen backbones")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out.with_suffix(".png"), dpi=120)
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
