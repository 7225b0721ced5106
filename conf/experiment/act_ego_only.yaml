# @package _global_
# ACT egocentric only: wrist cameras through ResNet18, no exocentric view, frozen
defaults:
  - override /encoder: ego_only
  - override /policy: act

experiment_name: act_ego_only
