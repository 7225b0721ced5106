# @package _global_
# Robustness mechanism 4b (experiments/robustness/ R11): view_stable's mask image with insertion's
# peg and socket in different colours (conf/preprocess/view_stable_objects.yaml). Registered after
# view_stable's insertion cells, to test the reading that one `object` channel for both objects is
# why the mask image did not carry over to insertion. Identical to view_stable on the cube.
defaults:
  - override /preprocess: view_stable_objects
mechanism:
  name: view_stable_objects
  tag: +view_stable_objects
