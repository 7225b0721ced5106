# Visual alignment for real recordings (the paper's module): a detector's boxes prompt SAM2, which
# re-initialises every 2.5 s and tracks in between; any detection / segmentation failure bypasses
# inpainting. Needs the optional extra: pip install -e '.[sam2]' and the checkpoints below.
name: inpaint_sam2
cameras: exocentric
segmenter:
  kind: sam2
  config: configs/sam2.1/sam2.1_hiera_t.yaml   # a config inside the sam2 package
  checkpoint: ${oc.env:VIL_SAM2_CHECKPOINT,checkpoints/sam2.1_hiera_tiny.pt}   # null: random weights (plumbing only)
  detector:
    arch: fasterrcnn_mobilenet_v3_large_320_fpn  # torchvision detection model, fine-tuned on ~300 frames
    weights: ${oc.env:VIL_DETECTOR_WEIGHTS,checkpoints/arm_detector.pt}      # null: random weights (plumbing only)
    score_threshold: 0.5
  reinit_every_s: 2.5
  device: cpu
inpainter:
  kind: telea           # E2FGVI (the paper's) is not bundled; temporal suits a static camera
  radius: 3
work_size: [240, 320]
dilate: 2
min_fraction: 0.0001
max_fraction: 0.6
