# @package _global_
# The CPU-laptop scale (default): 50 demos at 96x128, which learns on a CPU (NOTES.md).
preset_name: quick
data:
  num_episodes: 50
  height: 96
  width: 128
