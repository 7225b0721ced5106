# @package _global_
# ACT baseline (Table I col. 1): one ResNet18 for every camera, trained at the backbone lr (ACT's default)
defaults:
  - override /encoder: shared_resnet18
  - override /policy: act

experiment_name: act
encoder:
  egocentric:
    freeze: false
  exocentric:
    freeze: false
