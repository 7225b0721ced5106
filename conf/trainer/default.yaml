# Training length and loop. epoch_mode: steps (plain optimiser steps) | episodes (the authors'
# "epoch" = one random frame per training episode; then max_steps = epochs x ceil(train episodes / batch)).
epoch_mode: steps
max_steps: 6000
epochs: null            # used with epoch_mode=episodes
batch_size: 16          # the global batch: with devices x num_nodes > 1 each process takes its share
steps_per_epoch: 100    # steps between validations in steps mode
ckpt_every: 500
# auto: bf16-mixed where the device computes bf16 natively (CUDA with bf16, a CPU with avx512_bf16 or
# AMX), 16-mixed on a GPU without bf16, otherwise 32-true (vil/core/runtime.py). Any Lightning value wins.
precision: auto
accelerator: auto       # auto | cpu | gpu | cuda
devices: 1              # processes per node (DDP when > 1): an int, or a list of GPU indices
num_nodes: 1            # nodes (SLURM through the submitit launcher: set tasks_per_node = devices)
strategy: auto          # auto | ddp | ddp_find_unused_parameters_true | ... (Lightning's names)
gradient_clip_val: null # clip the gradient norm at this value (LeRobot's ACT: 10); null: no clipping
compile: false          # torch.compile the policy (GPUs; the first steps pay the compile time)
progress: true
