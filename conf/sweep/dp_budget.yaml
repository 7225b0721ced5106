# @package _global_
# Choosing Diffusion Policy's quick-preset budget (Table I issue: a DP row that learns) without the
# table's evaluation seeds: DP trained at each candidate budget, evaluated on the training view only
# with evaluation seeds 5000-5019 (disjoint from Table I's 1000-1049). The rule, fixed before the
# cells run: the budget with the highest training-view success summed over both tasks; ties go to
# fewer steps. The chosen budget becomes DP's `quick_budget` (conf/policy/diffusion.yaml) and is stated
# in the table caption.
#   python -m vil.sweep -m +sweep=dp_budget hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1
defaults:
  - table1
  - _self_

sweep:
  name: dp_budget
  conditions: [same]
  eval_seed: 5000
  horizons: null   # the rule reads the task's own episode length only: no 700-step insertion evaluation

policy:
  optimizer:
    lr: 1.0e-3   # the candidates share one learning rate (the Table I issue's note: DP learns at it)

hydra:
  sweeper:
    params:
      experiment: dp
      task: transfer_cube,insertion
      seed: "0"
      trainer.max_steps: 2000,5000,10000
