"""Inpainters: fill the masked pixels of a frame with plausible background.
Every inpainter is `inpainter(frame, mask) -> frame` on (H, W, 3) uint8 frames and (H, W) bool masks
(True = remove), sees one camera's stream in order and starts a new one at `reset()`; the pipeline
(vil.align.pipeline) resizes to the working size and pastes back only the masked pixels, so an inpainter
may do anything to the others. The options: `mean` (the baseline), `telea` and `ns` (OpenCV, per frame)
and `temporal` (the median of each pixel's recent background observations: for a static camera the
background's flow, which the paper's E2FGVI propagates, is zero); docs/configs.md (`preprocess`)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["Inpainter", "MeanFill", "OpenCVInpainter", "TemporalInpainter"]


class Inpainter(Protocol):
    name: str

    def __call__(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray: ...

    def reset(self) -> None: ...


class MeanFill:
    name = "mean"
    kinds = ("mean",)

    def __call__(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        out = frame.copy()
        keep = ~mask
        out[mask] = frame[keep].mean(0).round().astype(np.uint8) if keep.any() else 0
        return out

    def reset(self) -> None:
        pass


class OpenCVInpainter:
    """cv2.inpaint with `kind` telea | ns; `radius` is the neighbourhood in pixels."""

    kinds = ("telea", "ns")

    def __init__(self, kind: str = "telea", radius: float = 3.0):
        import cv2

        flags = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}
        if kind not in flags:
            raise ValueError(f"unknown OpenCV inpainting method {kind!r}; valid: {list(flags)}")
        self.name, self.flag, self.radius = kind, flags[kind], float(radius)

    def __call__(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        import cv2

        return cv2.inpaint(np.ascontiguousarray(frame), mask.astype(np.uint8), self.radius, self.flag)

    def reset(self) -> None:
        pass


class TemporalInpainter:
    """Fill from recent unmasked observations of each pixel (static camera).

    A ring of the last `history` frames keeps, per pixel, the values seen as background; a masked
    pixel takes their median, else the last background value ever seen, else `fallback` inpaints it.
    "Background" is `static` when the segmenter provides it (measured: remembering every unmasked
    pixel stores the moving gripper and ghosts it back into the hole), else every unmasked pixel.
    `max_age`: last-seen values older than this many frames are not used."""

    name = "temporal"
    kinds = ("temporal",)

    def __init__(
        self, fallback: str = "telea", radius: float = 3.0, history: int = 9, max_age: int | None = None
    ):
        if history < 1:
            raise ValueError(f"temporal inpainter: history must be >= 1, got {history}")
        self.fallback = OpenCVInpainter(fallback, radius) if fallback != "mean" else MeanFill()
        self.history, self.max_age = int(history), max_age
        self.reset()

    def reset(self) -> None:
        self.ring: np.ndarray | None = None  # (K, H, W, 3)
        self.valid: np.ndarray | None = None  # (K, H, W): slot seen unmasked
        self.last: np.ndarray | None = None
        self.age: np.ndarray | None = None  # frames since each pixel was last seen unmasked
        self.i = 0

    uses_static = True  # accepts `static`: pixels known to be static background (safe to remember)

    def __call__(self, frame: np.ndarray, mask: np.ndarray, static: np.ndarray | None = None) -> np.ndarray:
        never = np.iinfo(np.int32).max
        seen = ~mask if static is None else (static & ~mask)
        if self.ring is None or self.ring.shape[1:] != frame.shape:
            self.ring = np.zeros((self.history, *frame.shape), np.uint8)
            self.valid = np.zeros((self.history, *frame.shape[:2]), bool)
            self.last = frame.copy()
            self.age = np.full(frame.shape[:2], never, np.int32)
        self.ring[self.i], self.valid[self.i] = frame, seen
        self.i = (self.i + 1) % self.history
        self.age = np.where(seen, 0, np.where(self.age == never, never, self.age + 1)).astype(np.int32)
        self.last[seen] = frame[seen]
        out = frame.copy()
        ys, xs = np.nonzero(mask)
        v = self.valid[:, ys, xs]  # (K, n)
        has = v.any(0)
        if has.any():
            vals = self.ring[:, ys[has], xs[has]].astype(np.float32)  # (K, m, 3)
            vals[~v[:, has]] = np.nan
            out[ys[has], xs[has]] = np.nanmedian(vals, axis=0).round().astype(np.uint8)
        age = self.age[ys, xs]
        old = (age != never) if self.max_age is None else (age <= self.max_age)
        use_last = ~has & old
        out[ys[use_last], xs[use_last]] = self.last[ys[use_last], xs[use_last]]
        rest = np.zeros(mask.shape, bool)
        rest[ys[~has & ~old], xs[~has & ~old]] = True
        if rest.any():
            filled = self.fallback(out, rest)
            out[rest] = filled[rest]
        return out
