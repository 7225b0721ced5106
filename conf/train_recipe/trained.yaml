# @package _global_
# LeRobot's budget with every backbone trunk trained at its own lr 1e-5 (ACT's and LeRobot's backbone
# lr) on live frames; adapters and the rest of the policy at the budget's lr. A trained `vil` is not
# the paper's VIL, whose exocentric trunk is frozen ImageNet.
defaults:
  - lerobot_budget
  - _self_
train_recipe:
  name: trained
  tag: _trained
freeze_backbones: false
trunk_lr: 1.0e-5
