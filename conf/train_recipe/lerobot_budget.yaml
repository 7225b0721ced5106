# @package _global_
# LeRobot 0.4.4's ACT budget as run here (experiments/lerobot/): batch 8, 3000 steps, constant lr 1e-4,
# no warm-up. Fixed from the reference implementation, never from a shifted-view result. Each policy
# states what this recipe means for it (`policy.budgets.lerobot`): DP keeps its own quick budget.
train_recipe:
  name: lerobot_budget
  tag: _lerobot_budget
trainer:
  batch_size: ${policy.budgets.lerobot.batch_size}
  max_steps: ${policy.budgets.lerobot.max_steps}
policy:
  optimizer:
    lr: ${policy.budgets.lerobot.lr}
  lr_backbone: ${policy.budgets.lerobot.lr_backbone}
  lr_schedule: ${policy.budgets.lerobot.lr_schedule}
  warmup_steps: ${policy.budgets.lerobot.warmup_steps}
