# @package _global_
# Robustness mechanism 2 (experiments/robustness/): trainable backbones on every camera with random
# shifts and colour jitter. Applied after the preset, so it wins over the quick preset's frozen trunks;
# live frames (no feature cache): the expensive mechanism.
mechanism:
  name: augment
  tag: +augment
freeze_backbones: false
policy:
  augment:
    shift_px: 4          # DrQ's ±4 px at 84 px; here 96x128
    color_jitter: 0.2    # brightness / contrast / saturation factors in [0.8, 1.2]
