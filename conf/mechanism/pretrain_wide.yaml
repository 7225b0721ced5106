# @package _global_
# `pretrain` with 10x the pretraining states (experiments/robustness/README.md, R7): the same objective,
# steps and cameras on 400 scripted episodes (8000 states) instead of 40, so each state is seen ~8
# times in 1000 steps of 64 instead of ~80. Added after `pretrain`'s trunk was found to retrieve its
# own states across views (92 %) but not unseen ones (chance). Result: R7 refuted, the same with 10x
# the states; the objective matches the lighting / table colour a state's two cameras share. First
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
