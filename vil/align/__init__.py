"""Visual alignment (the paper's §III-B.2): segment the manipulator, inpaint it away.

`build_aligner(cfg)` turns a `conf/preprocess/*.yaml` into an `Aligner`; the same object serves the
offline pass over a dataset (`preprocess_dataset`) and the online pass at every policy query. Its
parts are config groups of their own (`conf/preprocess/segmenter/`, `conf/preprocess/inpainter/`,
chosen with `preprocess/inpainter=temporal`), each option a `_target_` class: `build_part`.
"""

from vil.align.pipeline import Aligner, build_aligner, build_part, is_active
from vil.align.segment import SegmentationFailed, SimSegmenter

__all__ = ["Aligner", "SegmentationFailed", "SimSegmenter", "build_aligner", "build_part", "is_active"]
