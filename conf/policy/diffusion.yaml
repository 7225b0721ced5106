# Diffusion Policy as the VIL authors ran it (UMI's diffusion_policy: 224x224 centre crop, action
# horizon 16, 16 DDIM steps, re-query every 48 steps, gripper filter open > 0.7 / close < 0.5).
_target_: vil.models.diffusion.DiffusionPolicy
name: diffusion
crop: [224, 224]        # centre crop to 1:1, resized down to 224x224 (never up: 96x128 → 96x96)
hidden: 256             # the encoder's projection width: FiLM condition = cameras x hidden + qpos
horizon: 16             # predicted actions per chunk ...
action_stride: 3        # ... taken every 3 control steps: a chunk spans 48 steps
down_dims: [256, 512, 1024]
train_steps: 100        # DDPM noise levels
inference_steps: 16     # DDIM steps at evaluation
ema_power: 0.75         # EMA of the weights (evaluated), Diffusion Policy's warm-up
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 1.0e-4
  weight_decay: 1.0e-6
lr_backbone: 1.0e-5
lr_schedule: constant  # constant | cosine (decay to 0 at the last step, after warm-up)
warmup_steps: 500
query_every: 48         # re-query once a chunk is executed
gripper_filter: [0.5, 0.7]  # close below 0.5, open above 0.7 (the authors' fix for noisy grippers)
# The quick preset's budget for this policy (conf/preset/quick.yaml reads `max_steps` and `lr` here;
# ACT's 2000 steps at lr 2e-4 are the preset's own). Chosen by conf/sweep/dp_budget.yaml's rule on
# evaluation seeds 5000-5019, never Table I's (experiments/table1/results/dp_budget.md).
quick_budget:
  max_steps: 10000
  lr: 1.0e-3
# What a recipe of conf/train_recipe/ means for this policy: DP keeps its own quick budget under LeRobot's ACT
# budget (the quick preset's batch 32, cosine schedule and 100 warm-up steps, the steps and lr above).
budgets:
  lerobot: {batch_size: 32, max_steps: "${oc.select:policy.quick_budget.max_steps,2000}",
            lr: "${oc.select:policy.quick_budget.lr,2.0e-4}",
            lr_backbone: 2.0e-4, lr_schedule: cosine, warmup_steps: 100}
