# Visual alignment for real recordings (the paper's module): SAM2 prompted by a fine-tuned arm
# detector (conf/preprocess/segmenter/sam2.yaml); any detection / segmentation failure bypasses
# inpainting. Needs the optional extra: pip install -e '.[sam2]' and the checkpoints it names.
defaults:
  - segmenter: sam2
  - inpainter: telea   # E2FGVI (the paper's) is not bundled; temporal suits a static camera
  - _self_

name: inpaint_sam2
cameras: exocentric
work_size: [240, 320]
dilate: 2
min_fraction: 0.0001
max_fraction: 0.6
