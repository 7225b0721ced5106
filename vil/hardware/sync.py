"""Time synchronisation of sensor streams to camera frames.
`fit_clock` fits host = a + (1 + drift) * device on the samples' receive times, robustly (a receive time
is the device time plus a non-negative transport delay, so the lower envelope is the clock), and reports
the drift in ppm; `to_frames` interpolates a sensor stream at camera frame timestamps and refuses frames
that fall in a gap of the stream or outside it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ClockFit", "fit_clock", "to_frames", "find_gaps"]


@dataclass
class ClockFit:
    offset: float  # s
    drift_ppm: float
    residual_ms: float  # median residual of the receive delays above the fitted lower envelope

    def to_host(self, device_t: np.ndarray) -> np.ndarray:
        return self.offset + (1 + self.drift_ppm * 1e-6) * np.asarray(device_t)


def fit_clock(device_t: np.ndarray, host_t: np.ndarray, max_drift_ppm: float = 500.0) -> ClockFit:
    """host ≈ offset + (1 + drift) device, through the lower envelope of the receive delays."""
    d, h = np.asarray(device_t, float), np.asarray(host_t, float)
    if len(d) < 10:
        raise ValueError(f"clock fit needs at least 10 samples, got {len(d)}")
    # fit on the fastest-delivered sample of each of 20 time bins (transport delay is >= 0 and noisy)
    bins = np.array_split(np.arange(len(d)), 20)
    pick = np.array([b[np.argmin(h[b] - d[b])] for b in bins if len(b)])
    slope, offset = np.polyfit(d[pick], h[pick], 1)
    drift = (slope - 1) * 1e6
    if abs(drift) > max_drift_ppm:
        raise ValueError(
            f"clock drift {drift:.0f} ppm exceeds {max_drift_ppm:.0f} ppm: wrong units or a reset device clock"
        )
    res = h - (offset + slope * d)
    return ClockFit(float(offset), float(drift), float(1e3 * np.median(res - res.min())))


def find_gaps(t: np.ndarray, max_gap: float) -> list[tuple[float, float]]:
    t = np.asarray(t, float)
    i = np.nonzero(np.diff(t) > max_gap)[0]
    return [(float(t[k]), float(t[k + 1])) for k in i]


def to_frames(
    sample_t: np.ndarray, values: np.ndarray, frame_t: np.ndarray, max_gap: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """Values linearly interpolated at `frame_t`, and a validity mask (False inside a gap longer than
    `max_gap` seconds or outside the stream)."""
    st, v, ft = np.asarray(sample_t, float), np.asarray(values, float), np.asarray(frame_t, float)
    out = (
        np.stack([np.interp(ft, st, v[:, j]) for j in range(v.shape[1])], 1)
        if v.ndim == 2
        else np.interp(ft, st, v)
    )
    ok = (ft >= st[0]) & (ft <= st[-1])
    k = np.clip(np.searchsorted(st, ft), 1, len(st) - 1)
    ok &= (st[k] - st[k - 1]) <= max_gap
    return out, ok
