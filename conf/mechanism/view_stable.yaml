# @package _global_
# Robustness mechanism 4 (experiments/robustness/): view-stable exocentric input, the gripper / object /
# table masks instead of the image (conf/preprocess/view_stable.yaml), offline on the data and online
# at every query. Privileged in simulation.
defaults:
  - override /preprocess: view_stable
mechanism:
  name: view_stable
  tag: +view_stable
