# @package _global_
# The paper's scale: 50 demos at 480x640 with shadows (a GPU machine for training).
preset_name: paper
weights: imagenet       # every backbone ImageNet-pretrained, as the paper (weights=random: random init)
data:
  num_episodes: 50
  height: 480
  width: 640
  shadows: true
policy:   # the VIL paper, appendix B: 480x640 inputs, hidden 512, batch 32, lr 3e-5 (backbone lr 5e-6: authors' code)
  hidden: 512
  ff: 3200
  n_vae_layers: 4
  optimizer:
    lr: 3.0e-5
  lr_backbone: 5.0e-6
trainer:
  max_steps: 20000      # ~ the paper's 4000 authors'-epochs of 40 episodes at batch 32 = 5000 steps, x4 margin
  batch_size: 32
  steps_per_epoch: 500
  ckpt_every: 1000
  precision: auto        # bf16 only where the device computes it natively (vil/core/runtime.py)
