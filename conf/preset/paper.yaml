# @package _global_
# The paper's scale: 50 demos at 480x640 with shadows (a GPU machine for training).
preset_name: paper
data:
  num_episodes: 50
  height: 480
  width: 640
  shadows: true
