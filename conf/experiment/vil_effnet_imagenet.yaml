# @package _global_
# VIL's structure with a real ImageNet-pretrained exocentric trunk: ResNet18 wrists (the top-level
# `weights=` switch, random by default), EfficientNet-Lite0 ImageNet, frozen, on the exocentric camera.
defaults:
  - override /encoder: hybrid_effnet
  - override /policy: act

experiment_name: vil_effnet_imagenet
encoder:
  exocentric:
    weights: imagenet   # the packaged file: no network
    freeze: true
