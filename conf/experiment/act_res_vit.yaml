# @package _global_
# ACT res&vit: ResNet18 wrist, DINOv2 ViT-S/14 exocentric, frozen
defaults:
  - override /encoder: res_vit
  - override /policy: act

experiment_name: act_res_vit
