# @package _global_
# ACT all swin: Swin-T on every camera, frozen
defaults:
  - override /encoder: all_swin
  - override /policy: act

experiment_name: act_all_swin
