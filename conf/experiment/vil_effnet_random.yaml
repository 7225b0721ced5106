# @package _global_
# The control of vil_effnet_imagenet: the identical architecture with the exocentric EfficientNet-Lite0
# randomly initialised (init seed 0), frozen. The two differ in the exocentric weights only.
defaults:
  - override /encoder: hybrid_effnet
  - override /policy: act

experiment_name: vil_effnet_random
encoder:
  exocentric:
    weights: null
    freeze: true
