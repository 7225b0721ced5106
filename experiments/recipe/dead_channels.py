"""The dead-channel diagnostic of the recipe study (LOG.md, 09:05 entry): how far a trained vil
policy's standardised exocentric trunk features leave their training range when the camera moves.

    python -m experiments.recipe.dead_channels --run-dir outputs/recipe/e4/seed0

For each paper view the exocentric camera is aimed there and `--frames` reset frames are rendered
(no policy acts; seeds 5000 on, off the evaluation seeds) at the policy's training resolution. Each
frame goes through the policy's own exocentric trunk and its fitted statistics (`FeatureStats`: the
per-channel training mean and std, floored at 1e-3 when fitted), and the diagnostic reports the largest
|z| per view, the channel that reaches it, the 99.9th percentile of all |z|, and the channels whose
training std is under 1e-2 ("quiet": dead or nearly so on the training view). Writes
`results/dead_channels_<cell>.{json,md,png}`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vil.core.io import atomic_write_json, atomic_write_text
from vil.core.plots import save_figure
from vil.models.policy_io import load_policy
from vil.sim import AlohaEnv, named_viewpoints
from vil.sim.cameras import PAPER_VIEW_OPTIONS

HERE = Path(__file__).resolve().parent
QUIET_STD = 1e-2
SEED = 5000


def _frames(task: str, cam: str, view: Any, n: int, hw: tuple[int, int], shadows: bool) -> np.ndarray:
    """(n, H, W, 3) uint8 reset frames of the exocentric camera `cam` aimed at `view`."""
    env = AlohaEnv(task, viewpoints={cam: view}, height=hw[0], width=hw[1], shadows=shadows)
    try:
        out = []
        for i in range(n):
            env.reset(seed=SEED + i)
            out.append(env.render([cam])[cam])
        return np.stack(out)
    finally:
        env.close()


@torch.no_grad()
def measure(run_dir: Path, n_frames: int = 12) -> dict[str, Any]:
    policy, _norm, cfg = load_policy(run_dir)
    enc = policy.encoder
    cam = enc.exocentric
    st, bb = enc.stats[cam], enc.backbone_for(cam)
    mean, std = st.mean.double(), st.std.double()
    data = cfg["data"]
    hw = (int(data["height"]), int(data["width"]))
    quiet = [int(c) for c in torch.nonzero(std < QUIET_STD).flatten()]
    views = dict(zip(PAPER_VIEW_OPTIONS, named_viewpoints().values(), strict=True))
    out: dict[str, Any] = {
        "run_dir": str(run_dir),
        "camera": cam,
        "feature_stats": enc.feature_stats,
        "standardised": bool(st.standardise),
        "frames_per_view": n_frames,
        "seeds": [SEED, SEED + n_frames - 1],
        "quiet_channels": {str(c): float(std[c]) for c in quiet},
        "views": {},
    }
    for name, vp in views.items():
        ims = _frames(cfg["task"]["name"], cam, vp, n_frames, hw, bool(data["shadows"]))
        x = torch.from_numpy(ims).permute(0, 3, 1, 2).float().div_(255)
        raw = bb.trunk_forward(x).double()  # (n, C, h, w)
        z = ((raw - mean[None, :, None, None]) / std[None, :, None, None]).abs()
        per_ch = z.amax(dim=(0, 2, 3))
        top = int(per_ch.argmax())
        out["views"][name] = {
            "max_abs_z": float(per_ch[top]),
            "channel": top,
            "p999_abs_z": float(torch.quantile(z.flatten().float(), 0.999)),
            "max_abs_z_quiet": float(per_ch[quiet].max()) if quiet else None,
            "max_abs_z_others": float(per_ch[[c for c in range(len(per_ch)) if c not in quiet]].max()),
            "per_channel_max": [round(float(v), 3) for v in per_ch],
        }
    return out


def _markdown(r: dict[str, Any]) -> str:
    lines = [
        f"# Dead-channel diagnostic: `{r['run_dir']}`",
        "",
        f"Exocentric camera `{r['camera']}`, statistics `{r['feature_stats']}` "
        f"({'standardised' if r['standardised'] else 'raw features: |z| is what standardising would give'}); "
        f"{r['frames_per_view']} reset frames per view (seeds {r['seeds'][0]}-{r['seeds'][1]}). "
        f"Quiet channels (training std < {QUIET_STD}): "
        + (", ".join(f"{c} ({s:.1e})" for c, s in r["quiet_channels"].items()) or "none"),
        "",
        "| view | max abs z (channel) | max abs z, quiet channels | max abs z, other channels | 99.9th pct |",
        "|---|---|---|---|---|",
    ]
    for v, m in r["views"].items():
        q = "-" if m["max_abs_z_quiet"] is None else f"{m['max_abs_z_quiet']:.1f}"
        lines.append(
            f"| {v} | {m['max_abs_z']:.1f} ({m['channel']}) | {q} | {m['max_abs_z_others']:.1f} | {m['p999_abs_z']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def _plot(r: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.2))
    for v, m in r["views"].items():
        ax.plot(m["per_channel_max"], lw=0.8, label=v)
    for c in r["quiet_channels"]:
        ax.axvline(int(c), color="k", lw=0.4, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("trunk channel (dotted: quiet on the training view)")
    ax.set_ylabel("max |z| over reset frames")
    ax.legend(frameon=False)
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-dir", type=Path, default=Path("outputs/recipe/e4/seed0"))
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args(argv)
    r = measure(args.run_dir, args.frames)
    cell = "_".join(args.run_dir.resolve().parts[-2:])
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out / f"dead_channels_{cell}.json", r)
    atomic_write_text(args.out / f"dead_channels_{cell}.md", _markdown(r))
    _plot(r, args.out / f"dead_channels_{cell}.png")
    print(_markdown(r))


if __name__ == "__main__":
    main()
