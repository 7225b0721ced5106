# Training length and loop. epoch_mode: steps (plain optimiser steps) | episodes (the authors'
# "epoch" = one random frame per training episode; then max_steps = epochs x ceil(train episodes / batch)).
epoch_mode: steps
max_steps: 6000
epochs: null            # used with epoch_mode=episodes
batch_size: 16
steps_per_epoch: 100    # steps between validations in steps mode
ckpt_every: 500
precision: 32-true      # bf16-mixed: CPU/GPU autocast
accelerator: auto
progress: true
