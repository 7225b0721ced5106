# @package _global_
# ACT res18&50: ResNet18 wrist, ResNet50 exocentric, frozen (the authors' code default)
defaults:
  - override /encoder: res18_res50
  - override /policy: act

experiment_name: act_res18_res50
