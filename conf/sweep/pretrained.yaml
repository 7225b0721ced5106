# @package _global_
# The pretrained-trunk study (experiments/pretrained/README.md) as a Hydra multirun: the core pair
# (EfficientNet-Lite0 ImageNet frozen on the exocentric camera, and its random-init control) x task x
# training seed, 50 trials per view (evaluation seeds 1000-1049). Same cell protocol and naming as
# Table I; at the end a callback writes the table of the folder.
#   python -m vil.sweep -m +sweep=pretrained                                   # the core pair, seeds 0-2
#   python -m vil.sweep -m +sweep=pretrained task=transfer_cube seed=0         # one seed of the cube
#   python -m vil.sweep -m +sweep=pretrained hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1
defaults:
  - table1   # the same cell protocol and naming
  - _self_

sweep:
  name: pretrained
  n_trials: ${oc.select:preset_eval.n_trials,50}   # the study: 50 trials per view (seeds 1000-1049)
  horizons: null   # its protocol is the task's own episode length (Table I's 700-step insertion extra is not)
  labels:          # beside Table I's (act, vil)
    vil_effnet_random: VIL res&effnet-lite0 (exo random init, frozen)
    vil_effnet_imagenet: VIL res&effnet-lite0 (exo ImageNet, frozen)
  table:
    stem: pretrained
    title: Frozen ImageNet features on the exocentric camera (experiments/pretrained/)
    rows: [act, vil, vil_effnet_random, vil_effnet_imagenet]   # the random-init baselines, the core pair
    others: ["*effnet*"]   # every EfficientNet experiment and its overlays (all_effnet_imagenet too)
    tasks: null            # the tasks the folders hold
    comparisons: []        # the study's verdicts: python -m experiments.pretrained.report
    compute: false

hydra:
  sweeper:
    params:
      experiment: vil_effnet_imagenet,vil_effnet_random
      task: transfer_cube,insertion
      seed: 0,1,2
  callbacks:
    table1:
      layout: pretrained
