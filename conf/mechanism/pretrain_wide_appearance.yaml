# @package _global_
# `pretrain` with both fixes together (experiments/robustness/README.md, R9): the lighting and table
# colour drawn per camera (R8's `render.appearance=view`, which closes the shared-appearance shortcut)
# *and* 10x the states (R7's `render.episodes=400`, 8000 states), so the trunk can no longer match a
# state by its appearance and has too many states to memorise. Same steps, cameras and objective.
# Its policy is worth training only if the trunk retrieves unseen states (R9's first half). First
#   python -m vil.pretrain mechanism=pretrain_wide_appearance
defaults:
  - pretrain
  - _self_
mechanism:
  name: pretrain_wide_appearance
  tag: +pretrain_wide_appearance
trunk:
  episodes: 400
  appearance: view
pretrain_weights: ${paths.output_dir}/pretrain/${trunk.backbone}_xview_wide_appearance_s${trunk.seed}.pt
