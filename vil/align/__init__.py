"""Visual alignment (the paper's §III-B.2): segment the manipulator, inpaint it away.

`build_aligner(cfg)` turns a `conf/preprocess/*.yaml` into an `Aligner`; the same object serves the
offline pass over a dataset (`preprocess_dataset`) and the online pass at every policy query.
"""

from vil.align.inpaint import INPAINTERS, make_inpainter
from vil.align.pipeline import SEGMENTERS, Aligner, build_aligner, is_active, make_segmenter
from vil.align.segment import SegmentationFailed, SimSegmenter

__all__ = [
    "Aligner",
    "INPAINTERS",
    "SEGMENTERS",
    "SegmentationFailed",
    "SimSegmenter",
    "build_aligner",
    "is_active",
    "make_inpainter",
    "make_segmenter",
]
