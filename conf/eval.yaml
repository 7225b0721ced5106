# Root config of `python -m vil.eval run_dir=<run> viewpoints=[same,symmetric,novel]`.
# The run folder brings everything else (task, image size, policy); viewpoints are option names of
# conf/viewpoint/. Results: <run_dir>/eval/<viewpoint option>/metrics.json (checkpoint=final), else
# <run_dir>/eval/<checkpoint>/<viewpoint option>/metrics.json.
defaults:
  - _self_
  - paths: default

run_dir: ???
checkpoint: final        # final | last | best (best = lowest validation L1 on the training cameras)
viewpoints: [same]
n_trials: 20             # the paper: 20 trials per view and seed
seed: 1000               # evaluation seeds seed, seed+1, ...: the same initial states for every method and view
query_every: null        # null: the policy's own (ACT: 35 of each 100-chunk, the authors' sim protocol; DP: 48)
temporal_ensemble: false # ACT's alternative: query every step, exp(-0.01 i) weights
max_steps: null          # null: the task's eval_len (cube 400, insertion 400; the authors used 700)
threads: 2
progress: true

hydra:
  job:
    chdir: false
  run:
    dir: ${run_dir}/eval
  output_subdir: null
