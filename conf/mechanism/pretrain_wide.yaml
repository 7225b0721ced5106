# @package _global_
# `pretrain` with 10x the pretraining states (experiments/robustness/README.md, R7): the same objective,
# steps and cameras on 400 scripted episodes (8000 states) instead of 40, so each state is seen ~8
# times in 1000 steps of 64 instead of ~80 (what it measured: experiments/robustness/). First
#   python -m vil.pretrain mechanism=pretrain_wide
defaults:
  - pretrain
  - _self_
mechanism:
  name: pretrain_wide
  tag: +pretrain_wide
trunk:
  episodes: 400
pretrain_weights: ${paths.output_dir}/pretrain/${trunk.backbone}_xview_wide_s${trunk.seed}.pt
