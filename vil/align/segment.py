"""Segmenters: which pixels of a frame show the manipulator (arm or hand) to be removed.
Every segmenter is `segmenter(frame, aux) -> (H, W) bool mask`, raises `SegmentationFailed` when it
cannot say (the frame then passes through unchanged and is counted), starts a new stream at `reset()`,
and may offer `static_mask(aux)`, the pixels known to be static background, which temporal inpainters
learn from; `aux` carries `t` (seconds since the stream started) for trackers and `classes` (a MuJoCo
class map) for the ground truth. `SimSegmenter` removes the MuJoCo classes in `remove` (default the arm,
as the paper: gripper and fingers stay); `Sam2Segmenter` is vil.align.sam2's."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np

__all__ = ["Segmenter", "SegmentationFailed", "SimSegmenter"]


class SegmentationFailed(RuntimeError):
    """The segmenter has no mask for this frame (no detection, a lost track, ...)."""


class Segmenter(Protocol):
    name: str
    needs_classes: bool  # True: the caller must put a simulation class map in aux["classes"]

    def __call__(self, frame: np.ndarray, aux: Mapping[str, Any]) -> np.ndarray: ...

    def reset(self) -> None: ...


class SimSegmenter:
    """Ground truth in simulation: pixels whose class is in `remove`."""

    name = "sim"
    kinds = ("sim",)
    needs_classes = True

    def __init__(self, remove: Sequence[str] = ("arm",)):
        from vil.sim.env import seg_values

        if not remove:
            raise ValueError("segmenter remove=[]: name at least one class to remove, e.g. [arm]")
        values = seg_values(remove, "segmenter remove")
        if "gripper" in remove:
            raise ValueError(
                "segmenter remove must keep the gripper (the policy's action grounding); drop 'gripper'"
            )
        self.remove = list(remove)
        self.values = np.array(values, np.uint8)

    def __call__(self, frame: np.ndarray, aux: Mapping[str, Any]) -> np.ndarray:
        classes = aux.get("classes") if aux else None
        if classes is None:
            raise ValueError(
                "the simulation segmenter needs aux['classes'] (AlohaEnv.segment of the same frame)"
            )
        if classes.shape != frame.shape[:2]:
            raise ValueError(f"class map {classes.shape} does not match the frame {frame.shape[:2]}")
        return np.isin(classes, self.values)

    def static_mask(self, aux: Mapping[str, Any]) -> np.ndarray | None:
        """Pixels of the static background (table, room): what a background memory may learn."""
        from vil.sim.env import SEG_CLASSES

        classes = aux.get("classes") if aux else None
        if classes is None:
            return None
        return np.isin(classes, [SEG_CLASSES["background"], SEG_CLASSES["table"]])

    def reset(self) -> None:
        pass
