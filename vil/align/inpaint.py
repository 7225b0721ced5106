"""Inpainters: fill the masked pixels of a frame with plausible background.

Every inpainter has the same call, `inpainter(frame, mask) -> frame`, on (H, W, 3) uint8 frames and
(H, W) bool masks (True = remove). They see one camera's stream in order; `reset()` starts a new
stream (a new episode). The pipeline (`vil.align.pipeline`) resizes to the working size and pastes
back only the masked pixels, so an inpainter may do anything to unmasked pixels.

- `mean`: every masked pixel gets the mean colour of the unmasked ones (the baseline to beat).
- `telea`, `ns`: OpenCV's fast-marching (Telea 2004) and Navier-Stokes (Bertalmio 2001) per frame.
- `temporal`: background propagation for a static camera: a per-pixel memory of the last colour seen
  while that pixel was unmasked; masked pixels take it where it exists, the rest falls back to a
  per-frame inpainter. The paper's E2FGVI propagates flow-guided content across frames; for a fixed
  camera the flow of the background is zero, which is what this exploits.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["INPAINTERS", "Inpainter", "MeanFill", "OpenCVInpainter", "TemporalInpainter", "make_inpainter"]


class Inpainter(Protocol):
    name: str

    def __call__(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray: ...

    def reset(self) -> None: ...


class MeanFill:
    name = "mean"

    def __call__(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        out = frame.copy()
        keep = ~mask
        out[mask] = frame[keep].mean(0).round().astype(np.uint8) if keep.any() else 0
        return out

    def reset(self) -> None:
        pass


class OpenCVInpainter:
    """cv2.inpaint with `method` telea | ns; `radius` is the neighbourhood in pixels."""

    def __init__(self, method: str = "telea", radius: float = 3.0):
        import cv2

        flags = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}
        if method not in flags:
            raise ValueError(f"unknown OpenCV inpainting method {method!r}; valid: {list(flags)}")
        self.name, self.flag, self.radius = method, flags[method], float(radius)

    def __call__(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        import cv2

        return cv2.inpaint(np.ascontiguousarray(frame), mask.astype(np.uint8), self.radius, self.flag)

    def reset(self) -> None:
        pass


class TemporalInpainter:
    """Fill from the last unmasked observation of each pixel (static camera); `fallback` fills
    pixels never seen unmasked. `max_age`: memories older than this many frames are not used."""

    name = "temporal"

    def __init__(self, fallback: str = "telea", radius: float = 3.0, max_age: int | None = None):
        self.fallback = OpenCVInpainter(fallback, radius) if fallback != "mean" else MeanFill()
        self.max_age = max_age
        self.reset()

    def reset(self) -> None:
        self.memory: np.ndarray | None = None
        self.age: np.ndarray | None = None  # frames since each pixel was last seen unmasked

    def __call__(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        if self.memory is None or self.memory.shape != frame.shape:
            self.memory = frame.copy()
            self.age = np.where(mask, np.iinfo(np.int32).max, 0).astype(np.int32)
        else:
            self.age = np.where(mask, np.minimum(self.age, np.iinfo(np.int32).max - 1) + 1, 0).astype(np.int32)
            self.memory[~mask] = frame[~mask]
        never = self.age == np.iinfo(np.int32).max
        stale = never if self.max_age is None else never | (self.age > self.max_age)
        known = mask & ~stale
        out = frame.copy()
        out[known] = self.memory[known]
        rest = mask & stale
        if rest.any():
            filled = self.fallback(out, rest)
            out[rest] = filled[rest]
        return out


INPAINTERS = {
    "mean": MeanFill,
    "telea": lambda **kw: OpenCVInpainter("telea", **kw),
    "ns": lambda **kw: OpenCVInpainter("ns", **kw),
    "temporal": TemporalInpainter,
}


def make_inpainter(name: str, **kwargs) -> Inpainter:
    if name not in INPAINTERS:
        raise ValueError(f"unknown inpainter {name!r}; valid: {list(INPAINTERS)}")
    return INPAINTERS[name](**kwargs)
