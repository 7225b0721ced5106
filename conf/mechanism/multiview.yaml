# @package _global_
# Robustness mechanism 5 (experiments/robustness/): multi-viewpoint demonstrations, the non-zero-shot
# upper bound (training views refused within 15 deg of the test views; data/multiview.yaml).
defaults:
  - override /data: multiview
mechanism:
  name: multiview
  tag: +multiview
