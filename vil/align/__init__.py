"""Visual alignment (the paper's §III-B.2): segment the manipulator, inpaint it away.
`build_aligner(cfg)` turns a `conf/preprocess/` option into one `Aligner`, the same object for the
offline pass over a dataset (`preprocess_dataset`) and the online pass at every policy query, so
training and evaluation frames are aligned by the same code; its segmenter and inpainter are `_target_`
classes of their own config groups (`conf/preprocess/segmenter/`, `conf/preprocess/inpainter/`), built
by `build_part`. User guide: docs/configs.md (`preprocess`)."""

from vil.align.pipeline import Aligner, build_aligner, build_part, is_active
from vil.align.segment import SegmentationFailed, SimSegmenter

__all__ = ["Aligner", "SegmentationFailed", "SimSegmenter", "build_aligner", "build_part", "is_active"]
