"""Inpainting quality against simulation ground truth: the same frame rendered without the arms.
`heldout_streams` plays scripted episodes from held-out seeds (evaluation seeds, never training ones)
and yields, every `stride` steps, the camera's frame, its arm-free render and the class map;
`score_inpainters` runs every inpainter through the same streams in order (temporal ones need the
history) and scores the filled pixels by PSNR and SSIM inside the mask only. The study that uses it:
experiments/alignment/."""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["heldout_streams", "masked_psnr", "masked_ssim", "score_inpainters"]


def masked_psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """PSNR (dB, peak 255) over the masked pixels (all channels)."""
    m = np.asarray(mask, bool)
    if not m.any():
        raise ValueError("masked_psnr: empty mask")
    d = a.astype(np.float64)[m] - b.astype(np.float64)[m]
    mse = float((d**2).mean())
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def masked_ssim(a: np.ndarray, b: np.ndarray, mask: np.ndarray, sigma: float = 1.5) -> float:
    """Mean of the SSIM map (Wang et al. 2004: Gaussian window sigma 1.5, K1 0.01, K2 0.03, on the
    luma) over the masked pixels; windows reach outside the mask, as for any local statistic."""
    import cv2

    m = np.asarray(mask, bool)
    if not m.any():
        raise ValueError("masked_ssim: empty mask")

    def luma(x):
        x = x.astype(np.float64)
        return x if x.ndim == 2 else x @ np.array([0.299, 0.587, 0.114])

    x, y = luma(a), luma(b)
    blur = lambda z: cv2.GaussianBlur(z, (0, 0), sigma)  # noqa: E731
    mx, my = blur(x), blur(y)
    vx, vy, cxy = blur(x * x) - mx**2, blur(y * y) - my**2, blur(x * y) - mx * my
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
    return float(s[m].mean())


def heldout_streams(
    task: str,
    seeds: Sequence[int],
    camera: str = "left",
    height: int = 240,
    width: int = 320,
    stride: int = 4,
    appearance: str = "robot",
    viewpoint: Any = None,
) -> Iterator[list[dict[str, np.ndarray]]]:
    """Per seed, a list of {frame, clean, classes} every `stride` steps of the scripted episode."""
    from vil.sim import AlohaEnv
    from vil.sim.scripted import ee_joint_trajectory

    vps = {camera: viewpoint} if viewpoint is not None else None
    env = AlohaEnv(task, viewpoints=vps, height=height, width=width, appearance=appearance)
    ee = AlohaEnv(task, control="ee")
    try:
        for seed in seeds:
            actions, pose, _ = ee_joint_trajectory(ee, int(seed), env.task.episode_len)
            env.reset(object_pose=pose)
            stream = []
            for t in range(len(actions)):
                if t % stride == 0:
                    stream.append(
                        {
                            "frame": env.render([camera])[camera],
                            "clean": env.render([camera], hide=["arm"])[camera],
                            "classes": env.segment([camera])[camera],
                        }
                    )
                env.step(actions[t])
            yield stream
    finally:
        env.close()
        ee.close()


def score_inpainters(
    streams: Sequence[Sequence[Mapping[str, np.ndarray]]],
    inpainters: Mapping[str, Mapping[str, Any]],
    base: Mapping[str, Any],
    skip_first: int = 0,
) -> dict[str, dict[str, Any]]:
    """Run each inpainter config (`{"kind": ..., **kw}`) through the aligner defined by `base` (a
    preprocess config without its inpainter) over every stream; masked PSNR / SSIM per frame (the
    pasted pixels: the dilated mask), medians and means, plus per-frame latency of segment+inpaint."""
    from vil.align.pipeline import build_aligner

    out: dict[str, dict[str, Any]] = {}
    for name, icfg in inpainters.items():
        aligner = build_aligner({**base, "inpainter": dict(icfg), "name": name})
        psnr, ssim, ms = [], [], []
        for stream in streams:
            aligner.reset()
            for i, rec in enumerate(stream):
                t0 = time.perf_counter()
                filled = aligner(rec["frame"], {"classes": rec["classes"]})
                ms.append(1000 * (time.perf_counter() - t0))
                changed = aligner.last_mask
                if changed is None:  # passed through: score the segmented pixels left unfilled
                    changed = np.isin(rec["classes"], aligner.segmenter.values)
                if i < skip_first or not changed.any():
                    continue
                psnr.append(masked_psnr(filled, rec["clean"], changed))
                ssim.append(masked_ssim(filled, rec["clean"], changed))
        out[name] = {
            "frames_scored": len(psnr),
            "psnr_median": float(np.median(psnr)),
            "psnr_mean": float(np.mean(psnr)),
            "ssim_median": float(np.median(ssim)),
            "ssim_mean": float(np.mean(ssim)),
            "ms_median": float(np.median(ms)),
            "bypass": {k: v for k, v in aligner.stats.items() if k.startswith("bypass")},
            "psnr": psnr,
            "ssim": ssim,
        }
    return out
