# @package _global_
# Seconds: plumbing checks and tests. Tiny images, two episodes.
preset_name: smoke
data:
  num_episodes: 2
  height: 48
  width: 64
  workers: 1
  multisample: 0
