# @package _global_
# Not a robustness mechanism but a variable (experiments/robustness/ R13, registered 2026-12-15 before
# its first cell): every camera at twice the quick preset's size, 192x256, after the preset so it wins.
# A frozen ResNet18 trunk then gives 6x8 feature tokens per camera instead of 3x4. The data must be
# recorded at that size first (the train command's data folder is scripted_left_192x256):
#   python -m vil.collect task=insertion data.height=192 data.width=256
data:
  height: 192
  width: 256
mechanism:
  name: hires
  tag: +hires
