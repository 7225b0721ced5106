"""A LeRobotDataset's statistics, exact: min max mean std count q01..q99 of vector features over every
frame (`vector_stats`), and of images per channel in [0, 1] from uint8 pixel histograms of every frame
(`histogram`, `image_stats`; LeRobot samples and bins)."""

from __future__ import annotations

import numpy as np

__all__ = ["QUANTILES", "histogram", "image_stats", "vector_stats"]

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def vector_stats(x: np.ndarray) -> dict[str, list]:
    """min max mean std count q01..q99 over the frames (axis 0) of (N, D) values, as LeRobot lists them."""
    x = x.reshape(len(x), -1)
    out = {
        "min": x.min(0).tolist(),
        "max": x.max(0).tolist(),
        "mean": x.mean(0, dtype=np.float64).tolist(),
        "std": x.std(0, dtype=np.float64).tolist(),
        "count": [len(x)],
    }
    qs = np.quantile(x.astype(np.float64), QUANTILES, axis=0)
    out.update({_qname(q): v.tolist() for q, v in zip(QUANTILES, qs, strict=True)})
    return out


def _qname(q: float) -> str:
    return f"q{round(q * 100):02d}"


def histogram(frames: np.ndarray) -> np.ndarray:
    """(3, 256) per-channel counts of (T, H, W, 3) uint8 frames."""
    return np.stack([np.bincount(frames[..., c].ravel(), minlength=256) for c in range(3)])


def image_stats(hist: np.ndarray, n_frames: int) -> dict[str, list]:
    """Per-channel stats in [0, 1], shaped (3, 1, 1) as LeRobot's, exact from the pixel histogram."""
    v = np.arange(256) / 255.0
    n = hist.sum(1)
    mean = hist @ v / n
    std = np.sqrt(np.maximum(hist @ v**2 / n - mean**2, 0.0))
    cdf = np.cumsum(hist, 1) / n[:, None]
    nz = hist > 0

    def col(a) -> list:
        return np.asarray(a, np.float64).reshape(3, 1, 1).tolist()

    out = {
        "min": col([v[np.argmax(nz[c])] for c in range(3)]),
        "max": col([v[255 - np.argmax(nz[c, ::-1])] for c in range(3)]),
        "mean": col(mean),
        "std": col(std),
        "count": [int(n_frames)],
    }
    for q in QUANTILES:  # the lower quantile (inverted CDF) of the pixel values
        out[_qname(q)] = col([v[np.searchsorted(cdf[c], q)] for c in range(3)])
    return out
