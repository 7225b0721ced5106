# @package _global_
# Diffusion Policy baseline (Table I col. 2): a ResNet18 per camera, trained (UMI/DP's default).
defaults:
  - override /encoder: resnet18
  - override /policy: diffusion

experiment_name: dp
encoder:
  egocentric:
    freeze: false
  exocentric:
    freeze: false
