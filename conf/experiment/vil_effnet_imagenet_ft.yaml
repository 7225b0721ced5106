# @package _global_
# vil_effnet_imagenet with the exocentric EfficientNet-Lite0 fine-tuned from its ImageNet weights
# instead of frozen: ACT's recipe (backbone lr 1e-5, the ACT paper's), on live frames. `finetune: true`
# keeps the trunk trained under a preset that freezes every backbone (quick: freeze_backbones).
# The frozen-vs-fine-tuned comparison of experiments/pretrained/ (P3).
defaults:
  - override /encoder: hybrid_effnet
  - override /policy: act

experiment_name: vil_effnet_imagenet_ft
encoder:
  exocentric:
    weights: imagenet
    freeze: false
    finetune: true
    lr: 1.0e-5
