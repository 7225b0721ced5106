# @package _global_
# VIL (ours in the paper): ResNet18 wrist + Swin-T exocentric, frozen (paper appendix B)
defaults:
  - override /encoder: hybrid
  - override /policy: act

experiment_name: vil
