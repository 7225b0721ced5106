# The paper's segmenter for real recordings: a detector's boxes prompt SAM2, which re-initialises
# every `reinit_every_s` and tracks in between. Needs the optional extra: pip install -e '.[sam2]'.
_target_: vil.align.sam2.Sam2Segmenter
kind: sam2
config: configs/sam2.1/sam2.1_hiera_t.yaml   # a config inside the sam2 package
checkpoint: ${oc.env:VIL_SAM2_CHECKPOINT,checkpoints/sam2.1_hiera_tiny.pt}   # null: random weights (plumbing only)
detector:
  arch: fasterrcnn_mobilenet_v3_large_320_fpn  # torchvision detection model, fine-tuned on ~300 frames
  weights: ${oc.env:VIL_DETECTOR_WEIGHTS,checkpoints/arm_detector.pt}      # null: random weights (plumbing only)
  score_threshold: 0.5
reinit_every_s: 2.5
device: cpu
