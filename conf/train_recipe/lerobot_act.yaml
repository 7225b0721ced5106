# @package _global_
# vil's ACT set to LeRobot 0.4.4's ACT recipe wherever the two differ (read line by line; the parity
# row of experiments/recipe/): the `trained` budget and trunk, all 50 episodes, a 4-layer CVAE encoder,
# raw trunk features (no per-channel standardisation), Xavier-uniform transformer weights and N(0, 1)
# learned embeddings, a final decoder LayerNorm, the L1 mean over every chunk entry (padded ones count
# as zero), gradient norm clipped at 10.
defaults:
  - trained
  - _self_
train_recipe:
  name: lerobot_act
  tag: _lerobot_act
loader:
  train_split: 1.0
encoder:
  feature_stats: none
policy:
  n_vae_layers: 4
  init: lerobot
  decoder_norm: true
  l1_reduction: all
trainer:
  gradient_clip_val: 10.0
