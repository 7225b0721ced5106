# Weights & Biases; runs offline unless a key is configured (WANDB_API_KEY or `wandb login`).
_target_: lightning.pytorch.loggers.WandbLogger
project: vil
save_dir: ${run_dir}
name: ${experiment_name}-${task.name}-seed${seed}
offline: null          # null: offline unless an API key is configured
