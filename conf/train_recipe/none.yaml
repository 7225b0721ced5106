# @package _global_
# No recipe overlay: the preset's own training budget (experiments/recipe/ compares the others).
# A recipe sets how a policy trains after the preset has set the scale; its `tag` is appended to the
# run folder's experiment name and to a sweep's folder (table1_quick<tag>).
train_recipe:
  name: none
  tag: ""
