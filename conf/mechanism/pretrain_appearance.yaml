# @package _global_
# `pretrain` with the lighting and table colour drawn per camera instead of per state
# (experiments/robustness/README.md, R8): the two positives of the contrastive loss then share only
# the scene, so the shortcut found by experiments/robustness/invariance.py (matching the appearance a
# state's cameras shared) is closed. Same 800 states, 1000 steps, cameras and objective. First
#   python -m vil.pretrain mechanism=pretrain_appearance
defaults:
  - pretrain
  - _self_
mechanism:
  name: pretrain_appearance
  tag: +pretrain_appearance
trunk:
  appearance: view
pretrain_weights: ${paths.output_dir}/pretrain/${trunk.backbone}_xview_appearance_s${trunk.seed}.pt
