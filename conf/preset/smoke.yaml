# @package _global_
# Seconds: plumbing checks and tests. Tiny images, two episodes.
preset_name: smoke
data:
  num_episodes: 2
  height: 48
  width: 64
  workers: 1
  multisample: 0
policy:
  chunk_size: 20
  horizon: 8            # diffusion policy (ignored by ACT)
  down_dims: [16, 32]
  hidden: 32
  ff: 64
  heads: 2
  n_encoder_layers: 1
  n_decoder_layers: 1
  n_vae_layers: 1
  optimizer:
    lr: 1.0e-3
  lr_backbone: 1.0e-4
trainer:
  max_steps: 20
  batch_size: 8
  steps_per_epoch: 10
  ckpt_every: 10
  progress: false
preset_eval:            # sweeps at this preset: plumbing-sized rollouts
  n_trials: 2
  max_steps: 40
  videos: 1
