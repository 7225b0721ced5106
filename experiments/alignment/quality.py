"""Inpainting quality against arm-free ground truth, per inpainter, inside the mask only.

    python -m experiments.alignment.quality                 # 10 held-out episodes, both looks
    python -m experiments.alignment.quality --seeds 1100 1102 --stride 20   # a quick look

Held-out frames: scripted transfer-cube episodes from seeds 1100.. (evaluation-range seeds, never
used for training), the `left` camera at 240x320 (the paper's working size), every `--stride` steps.
For each frame: the rendered frame, the same state rendered without the arms (the ground truth behind
the arm) and the segmentation. Every inpainter runs through the episodes in order through the same
`Aligner` as training and evaluation (sim segmenter, 1 px dilation); PSNR and SSIM are computed on
the pasted pixels only. Writes quality.json, quality.md, quality.png, examples.png into `--out`
(default: results/ here).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
INPAINTERS = {
    "mean": {"kind": "mean"},
    "telea": {"kind": "telea", "radius": 3},
    "ns": {"kind": "ns", "radius": 3},
    "temporal": {"kind": "temporal", "history": 9},
}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(1100, 1110)))
    ap.add_argument("--stride", type=int, default=4)
    ap.add_argument("--looks", nargs="+", default=["robot", "handheld"])
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    a = ap.parse_args(argv)

    from tqdm import tqdm

    import vil  # noqa: F401  (headless rendering)
    from vil.align.quality import heldout_streams, score_inpainters
    from vil.core.config import group_option

    base = group_option("preprocess", "inpaint_sim")
    results, examples = {}, {}
    for look in a.looks:
        t0 = time.perf_counter()
        streams = list(
            tqdm(
                heldout_streams(
                    "transfer_cube", a.seeds, height=a.height, width=a.width, stride=a.stride, appearance=look
                ),
                total=len(a.seeds),
                desc=f"render {look}",
            )
        )
        render_s = time.perf_counter() - t0
        res = score_inpainters(streams, INPAINTERS, base)
        results[look] = {"render_seconds": render_s, "inpainters": res}
        examples[look] = streams[0][len(streams[0]) // 2]
    summary = {
        "seeds": a.seeds,
        "stride": a.stride,
        "size": [a.height, a.width],
        "camera": "left",
        "mask": "sim segmentation of the arm class, dilated 1 px (the pasted pixels)",
        "results": {
            look: {
                k: {m: v for m, v in r.items() if m not in ("psnr", "ssim")}
                for k, r in d["inpainters"].items()
            }
            for look, d in results.items()
        },
    }
    a.out.mkdir(parents=True, exist_ok=True)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "quality.json").write_text(json.dumps(summary, indent=1))
    _markdown(summary, a.out / "quality.md")
    _plot(results, a.out / "quality.png")
    _examples(examples, base, a.out / "examples.png")
    print((a.out / "quality.md").read_text())
    return summary


def _markdown(s: dict, path: Path) -> None:
    lines = [
        f"Masked PSNR / SSIM against the arm-free render, {len(s['seeds'])} held-out episodes (seeds "
        f"{s['seeds'][0]}-{s['seeds'][-1]}), every {s['stride']} steps, {s['size'][0]}x{s['size'][1]}, camera left.",
        "",
        "| look | inpainter | frames | PSNR median (dB) | PSNR mean | SSIM median | SSIM mean | ms / frame (median) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for look, rs in s["results"].items():
        for k, r in rs.items():
            lines.append(
                f"| {look} | {k} | {r['frames_scored']} | {r['psnr_median']:.2f} | {r['psnr_mean']:.2f} | "
                f"{r['ssim_median']:.3f} | {r['ssim_mean']:.3f} | {r['ms_median']:.1f} |"
            )
    path.write_text("\n".join(lines) + "\n")


def _plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    looks = list(results)
    names = list(INPAINTERS)
    for ax, metric in zip(axes, ("psnr", "ssim"), strict=True):
        data, labels = [], []
        for look in looks:
            for n in names:
                data.append(results[look]["inpainters"][n][metric])
                labels.append(f"{n}\n{look}")
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
        ax.set_ylabel(f"masked {metric.upper()}" + (" (dB)" if metric == "psnr" else ""))
        ax.grid(alpha=0.3)
    fig.suptitle("Inpainting inside the arm mask vs the arm-free render (held-out frames)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _examples(examples: dict, base: dict, path: Path) -> None:
    import imageio.v2 as imageio

    from vil.align.pipeline import build_aligner

    rows = []
    for rec in examples.values():
        row = [rec["frame"], rec["clean"]]
        for n in ("mean", "telea", "ns"):  # per-frame inpainters (temporal needs its history)
            al = build_aligner({**base, "inpainter": INPAINTERS[n], "name": n})
            row.append(al(rec["frame"], {"classes": rec["classes"]}))
        rows.append(np.concatenate(row, 1))
    imageio.imwrite(path, np.concatenate(rows, 0))


if __name__ == "__main__":
    main()
