# @package _global_
# Robustness mechanism 1 (experiments/robustness/): the exocentric backbone initialised from in-domain
# self-supervised pretraining (python -m vil.pretrain; renders never within 15 deg of a test view),
# frozen. Run `python -m vil.pretrain` first (same paths) or set pretrain_weights=<file>.
mechanism:
  name: pretrain
  tag: +pretrain
pretrain_weights: ${paths.output_dir}/pretrain/resnet18_xview_s0.pt
encoder:
  shared: false          # the exocentric camera gets its own (pretrained) backbone
  exocentric:
    weights: ${pretrain_weights}
    freeze: true         # the pretrained features are used as they are
