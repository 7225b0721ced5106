# @package _global_
# Robustness mechanism 1 (experiments/robustness/): the exocentric backbone initialised from in-domain
# self-supervised pretraining (python -m vil.pretrain; renders never within 15 deg of a test view),
# frozen. Make its file first with `python -m vil.pretrain mechanism=pretrain` (the recipe below), or
# set pretrain_weights=<file>. Variants inherit this file and change only `trunk` and the file name.
mechanism:
  name: pretrain
  tag: +pretrain
trunk:                   # the recipe `python -m vil.pretrain mechanism=<this>` makes pretrain_weights
  backbone: resnet18     # with (backbone, seed, render.episodes, render.appearance); a policy on the
  seed: 0                # stated recipe keeps the fingerprint it had before `trunk` existed
  episodes: 40
  appearance: state
pretrain_weights: ${paths.output_dir}/pretrain/${trunk.backbone}_xview_s${trunk.seed}.pt
encoder:
  shared: false          # the exocentric camera gets its own (pretrained) backbone
  exocentric:
    weights: ${pretrain_weights}
    freeze: true         # the pretrained features are used as they are
