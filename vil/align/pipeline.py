"""Visual alignment: segment the manipulator, inpaint it away, paste back only the masked pixels.
`Aligner(segmenter, inpainter)` is the one code path of the offline pass (every frame of a dataset,
vil.align.preprocess) and the online one (every policy query, vil.evaluate.rollout). It works at the
paper's 240x320: larger frames are downsampled for inpainting and only the inpainted pixels are
upsampled into the full-size mask; smaller frames are processed at their own size, never upsampled. A
frame whose mask is empty, nearly everything, or whose segmenter raises `SegmentationFailed` passes
through unchanged and is counted in `stats`. User guide: docs/configs.md (`preprocess`)."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vil.align.inpaint import Inpainter
from vil.align.segment import SegmentationFailed, Segmenter

__all__ = ["Aligner", "build_aligner", "build_part", "is_active"]

STAT_KEYS = ("frames", "inpainted", "bypass_empty", "bypass_full", "bypass_failed")


def build_part(group: str, cfg: Mapping[str, Any]) -> Any:
    """A segmenter (`group="segmenter"`) or inpainter from its option, `conf/preprocess/<group>/
    <kind>.yaml` (`_target_` = the class, `kind`, the constructor's arguments; chosen with
    `preprocess/<group>=<kind>`), or from a saved or hand-written config with `kind` only. A user's
    own class goes in `_target_`; a built-in class must implement the `kind` it is given."""
    import inspect

    from vil.core.config import group_options, option_class

    if group not in ("segmenter", "inpainter"):
        raise ValueError(f"unknown preprocessing part {group!r}; valid: ['inpainter', 'segmenter']")
    d = dict(cfg)
    cls = option_class(f"preprocess/{group}", d, key="kind")
    target, kind = d.pop("_target_", None), d.pop("kind", None)
    kinds = getattr(cls, "kinds", None)
    if kind is not None and kinds is not None and kind not in kinds:
        raise ValueError(
            f"{group} kind={kind!r} with _target_={target!r}, which builds {list(kinds)}: choose the part "
            f"with preprocess/{group}=<kind> (valid: {group_options(f'preprocess/{group}')})"
        )
    if kind is not None and "kind" in inspect.signature(cls).parameters:
        d["kind"] = kind
    return cls(**d)


class Aligner:
    def __init__(
        self,
        segmenter: Segmenter,
        inpainter: Inpainter,
        work_size: tuple[int, int] = (240, 320),
        dilate: int = 1,
        min_fraction: float = 1e-4,
        max_fraction: float = 0.6,
        name: str = "aligned",
    ):
        if not 0 <= min_fraction < max_fraction <= 1:
            raise ValueError(
                f"need 0 <= min_fraction < max_fraction <= 1, got {min_fraction}, {max_fraction}"
            )
        self.segmenter, self.inpainter, self.name = segmenter, inpainter, name
        self.work_size = (int(work_size[0]), int(work_size[1]))
        self.dilate, self.min_fraction, self.max_fraction = (
            int(dilate),
            float(min_fraction),
            float(max_fraction),
        )
        self.stats = dict.fromkeys(STAT_KEYS, 0)
        self.seconds = {"segment": 0.0, "inpaint": 0.0}
        self.last_mask: np.ndarray | None = None  # the pixels the last call replaced (None: passed through)

    @property
    def needs_classes(self) -> bool:
        return bool(getattr(self.segmenter, "needs_classes", False))

    def reset(self) -> None:
        """A new stream (episode): trackers and temporal memories start again; stats accumulate."""
        self.segmenter.reset()
        self.inpainter.reset()

    def __call__(self, frame: np.ndarray, aux: Mapping[str, Any] | None = None) -> np.ndarray:
        import cv2

        self.stats["frames"] += 1
        self.last_mask = None
        t0 = time.perf_counter()
        try:
            mask = np.asarray(self.segmenter(frame, aux or {}), bool)
        except SegmentationFailed:
            self.stats["bypass_failed"] += 1
            return frame
        finally:
            self.seconds["segment"] += time.perf_counter() - t0
        frac = float(mask.mean())
        if frac < self.min_fraction:
            self.stats["bypass_empty"] += 1
            return frame
        if frac > self.max_fraction:
            self.stats["bypass_full"] += 1
            return frame
        t1 = time.perf_counter()
        H, W = frame.shape[:2]
        h, w = min(H, self.work_size[0]), min(W, self.work_size[1])
        static = None
        if getattr(self.inpainter, "uses_static", False) and hasattr(self.segmenter, "static_mask"):
            static = self.segmenter.static_mask(aux or {})
        small, m = frame, mask
        if (h, w) != (H, W):
            small = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
            m = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_AREA) > 0
            if static is not None:  # a working pixel is static only if all of it is
                static = cv2.resize(static.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) > 0.999
        k = np.ones((2 * max(self.dilate, 1) + 1,) * 2, np.uint8)
        if self.dilate > 0:
            m = cv2.dilate(m.astype(np.uint8), k) > 0  # anti-aliased edges carry the arm's colour
        if static is not None:
            static = cv2.erode(static.astype(np.uint8), k) > 0  # and so do the static region's edges
            filled = self.inpainter(small, m, static=static)
        else:
            filled = self.inpainter(small, m)
        full_mask = mask
        if (h, w) != (H, W):
            filled = cv2.resize(filled, (W, H), interpolation=cv2.INTER_LINEAR)
            full_mask = cv2.resize(m.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
        elif self.dilate > 0:
            full_mask = m
        out = frame.copy()
        out[full_mask] = filled[full_mask]
        self.last_mask = full_mask
        self.seconds["inpaint"] += time.perf_counter() - t1
        self.stats["inpainted"] += 1
        return out

    def summary(self) -> dict[str, Any]:
        n = max(self.stats["frames"], 1)
        return {
            "preprocess": self.name,
            **self.stats,
            "bypass_rate": 1.0 - self.stats["inpainted"] / n,
            "ms_per_frame": {k: 1000 * v / n for k, v in self.seconds.items()},
        }


class MaskImage:
    """A frame replaced by its segmentation, painted class by class. `channels`: three classes (or
    groups, `vil.sim.env.SEG_GROUPS`), one per RGB channel at 255, e.g. [gripper, object, table] as
    R, G, B. `palette`: class or group -> [r, g, b], for more classes than channels (disjoint: a
    pixel has one class, so any number of them stays lossless). Robustness mechanisms `view_stable`
    (channels) and `view_stable_objects` (a palette giving insertion's peg and socket their own
    colours): the exocentric input reduced to the layout of what matters, no appearance. Privileged
    in simulation (the segmentation render); a real rig would take the masks from the SAM2 module."""

    needs_classes = True

    def __init__(
        self,
        channels: Sequence[str] | None = ("gripper", "object", "table"),
        name: str = "view_stable",
        palette: Mapping[str, Sequence[int]] | None = None,
    ):
        from vil.sim.env import seg_values

        if palette is not None and channels is not None:
            raise ValueError(f"mask image {name!r}: give channels or palette, not both")
        if palette is None:
            if channels is None or len(channels) != 3:
                raise ValueError(
                    f"mask image channels={list(channels or [])}: need 3 (R, G, B), or a palette"
                )
            palette = {c: [255 * (i == k) for k in range(3)] for i, c in enumerate(channels)}
        self.colours: list[tuple[np.ndarray, np.ndarray]] = []
        seen: dict[int, str] = {}
        for cls, rgb in palette.items():
            rgb = [int(x) for x in rgb]
            if len(rgb) != 3 or not all(0 <= x <= 255 for x in rgb):
                raise ValueError(f"mask image palette {cls}={rgb}: need [r, g, b] in 0-255")
            values = seg_values([cls], "mask image classes")
            clash = sorted({seen[v] for v in values if v in seen})
            if clash:
                raise ValueError(f"mask image palette: {cls!r} overlaps {clash} (a pixel gets one colour)")
            seen.update(dict.fromkeys(values, cls))
            self.colours.append((np.array(values, np.uint8), np.array(rgb, np.uint8)))
        self.name = name
        self.stats = dict.fromkeys(STAT_KEYS, 0)

    def reset(self) -> None:
        pass

    def __call__(self, frame: np.ndarray, aux: Mapping[str, Any] | None = None) -> np.ndarray:
        classes = (aux or {}).get("classes")
        if classes is None:
            raise ValueError("the mask image needs aux['classes'] (AlohaEnv.segment of the same frame)")
        self.stats["frames"] += 1
        self.stats["inpainted"] += 1
        out = np.zeros((*classes.shape, 3), np.uint8)
        for values, rgb in self.colours:
            out[np.isin(classes, values)] = rgb
        return out

    def summary(self) -> dict[str, Any]:
        return {"preprocess": self.name, **self.stats, "bypass_rate": 0.0}


def is_active(cfg: Mapping[str, Any] | None) -> bool:
    if not cfg or cfg.get("name", "none") == "none":
        return False
    return cfg.get("segmenter") is not None or cfg.get("kind") == "masks"


def build_aligner(cfg: Mapping[str, Any]) -> Aligner | MaskImage:
    """From a `conf/preprocess/*.yaml` mapping."""
    if cfg.get("kind") == "masks":
        palette = cfg.get("palette")
        channels = cfg.get("channels", None if palette is not None else ("gripper", "object", "table"))
        return MaskImage(
            None if channels is None else tuple(channels),
            str(cfg.get("name", "masks")),
            None if palette is None else {str(k): list(v) for k, v in dict(palette).items()},
        )
    return Aligner(
        build_part("segmenter", cfg["segmenter"]),
        build_part("inpainter", cfg["inpainter"]),
        work_size=tuple(cfg.get("work_size", (240, 320))),
        dilate=int(cfg.get("dilate", 1)),
        min_fraction=float(cfg.get("min_fraction", 1e-4)),
        max_fraction=float(cfg.get("max_fraction", 0.6)),
        name=str(cfg.get("name", "aligned")),
    )
