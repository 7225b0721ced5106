# @package _global_
# The CPU-laptop scale (default): 50 demos at 96x128, which learns on a CPU (both tasks' training view
# 2000 steps with cosine decay: experiments/learning/, experiments/quick_steps/).
preset_name: quick
data:
  num_episodes: 50
  height: 96
  width: 128
freeze_backbones: true  # every backbone frozen (features cached): the CPU-affordable setting
policy:
  hidden: 256
  ff: 1024
  heads: 8
  n_encoder_layers: 4
  n_decoder_layers: 1
  n_vae_layers: 1
  optimizer:
    lr: ${oc.select:policy.quick_budget.lr,2.0e-4}   # a policy's own quick budget wins (conf/policy/*.yaml)
  lr_backbone: 2.0e-4
  warmup_steps: 100
  lr_schedule: cosine   # chosen in experiments/quick_steps (why: there)
  down_dims: [64, 128, 256]   # diffusion policy (ignored by ACT)
trainer:
  max_steps: ${oc.select:policy.quick_budget.max_steps,2000}   # ACT's; a policy may set its own
  batch_size: 32
  steps_per_epoch: 250
  ckpt_every: 250
  precision: auto        # bf16 only where the device computes it natively (vil/core/runtime.py)
