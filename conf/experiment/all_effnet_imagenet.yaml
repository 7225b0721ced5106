# @package _global_
# EfficientNet-Lite0 with its ImageNet weights, frozen, on every camera (wrists and exocentric): the
# "pretrained everywhere" overlay of experiments/pretrained/.
defaults:
  - override /encoder: all_effnet
  - override /policy: act

experiment_name: all_effnet_imagenet
encoder:
  egocentric:
    weights: imagenet
    freeze: true
  exocentric:
    weights: imagenet
    freeze: true
