# Root config of `python -m vil.pretrain`: in-domain self-supervised pretraining of the exocentric
# backbone on simulation renders that never include a test view (robustness mechanism `pretrain`).
#   python -m vil.pretrain mechanism=pretrain  # the file (and recipe: its `trunk`) that mechanism reads
#   python -m vil.train mechanism=pretrain     # the policy with that file as its exocentric weights
#   python -m vil.pretrain render.episodes=100 out=<file>   # any other recipe, to any file
defaults:
  - hydra: vil           # conf/hydra/vil.yaml: the Hydra settings every entry point shares
  - _self_
  - paths: default
  - mechanism: null         # pretrain, pretrain_wide, pretrain_appearance or pretrain_wide_appearance
  - override hydra/job_logging: disabled

backbone: ${oc.select:trunk.backbone,resnet18}
seed: ${oc.select:trunk.seed,0}
threads: ${oc.decode:${oc.env:VIL_THREADS,2}}  # torch threads (env VIL_THREADS, else 2)
verbose: false          # true: libraries' INFO lines (Lightning, torch, ...) and deprecation notes on the console
progress: true
overwrite: false
out: ${oc.select:pretrain_weights,${paths.output_dir}/pretrain/${backbone}_xview_s${seed}.pt}
render:
  task: transfer_cube
  episodes: ${oc.select:trunk.episodes,40}   # scripted episodes (seeds seed_offset..): object poses vary
  seed_offset: 5000         # far from the training (0..) and evaluation (1000..) seeds
  every: 20                 # a scene state every 20 steps -> 20 states per episode
  views: 2                  # cameras per state (the positives of the contrastive loss)
  height: 96
  width: 128
  cameras:
    azimuth: [-180, 180]
    elevation: [25, 80]
    distance: [0.6, 1.2]
    target_jitter: [0.1, 0.1, 0.05]
    roll: 5
    fovy: 78
  test_views: [symmetric, novel]   # never within min_test_separation_deg of these (right, top)
  min_test_separation_deg: 15
  appearance: ${oc.select:trunk.appearance,state}   # lighting + table colour drawn per `state` (both cameras share it) or per `view`
  light_scale: [0.6, 1.3]
  light_jitter: 0.3
  table_scale: [0.6, 1.4]
pretrain:
  steps: 1000               # pretraining steps (experiments/robustness/ has the loss curve and timing)
  batch: 64                 # states per step (2 views each)
  lr: 1.0e-3
  weight_decay: 1.0e-4
  warmup: 100
  temperature: 0.2
  proj_dim: 128
  shift_px: 4
  color_jitter: 0.2
  checkpoint_every: 100     # steps between resume checkpoints (<out>.ckpt, removed when done)

hydra:
  run:
    dir: ${paths.output_dir}/pretrain
