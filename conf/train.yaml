# Root config of `python -m vil.train experiment=vil task=transfer_cube seed=0`.
# Defaults order: the world and its data (task, viewpoint = the training view, data), the method
# (encoder → backbones, policy), how it runs (trainer, logger, paths), then the experiment overlay
# (a Table I column), the preset (scale), so a preset's size wins over an experiment's, and last a
# robustness mechanism overlay (none by default).
defaults:
  - hydra: vil           # conf/hydra/vil.yaml: the Hydra settings every entry point shares
  - _self_
  - task: transfer_cube
  - viewpoint: same
  - data: scripted
  - preprocess: none    # visual alignment of the exocentric frames (offline on data, online at eval)
  - encoder: shared_resnet18
  - policy: act
  - trainer: default
  - logger: csv
  - paths: default
  - calibration: sim     # the rig (handheld data); `sim` is the simulation's own gripper calibration
  - experiment: act
  - preset: quick
  - train_recipe: none  # a training-recipe overlay (conf/train_recipe/: lerobot_budget, trained, lerobot_act), after the preset
  - mechanism: none     # a robustness mechanism overlay (experiments/robustness/), after the preset

seed: 0
# Pretrained weights of every backbone of every experiment (unless an experiment or mechanism sets a
# side's own): null (each backbone's default: random init), random, imagenet (torchvision / timm
# weight enums; needs them downloaded), or a folder holding <backbone name>.pth files.
weights: null
threads: ${oc.decode:${oc.env:VIL_THREADS,2}}  # torch threads per job (env VIL_THREADS, else 2); sweep jobs x threads <= cores
verbose: false          # true: libraries' INFO lines (Lightning, torch, ...) and deprecation notes on the console
resume: true            # an existing run folder continues from its last checkpoint
freeze_backbones: null  # null: each experiment's own choice; true: a preset freezes all (says so in outputs)
trunk_lr: null          # the lr of every trained trunk whose backbone sets none (null: the policy's lr_backbone)
run_dir: ${paths.output_dir}/train/${experiment_name}${mechanism.tag}${train_recipe.tag}/${task.name}/seed${seed}
# How training reads the recorded data (`data` holds what was recorded and where: vil.collect's side).
loader:
  train_split: 0.8        # by episode, as the authors
  split_seed: 0
  skip_bad_episodes: false  # an episode with NaN/Inf in /action, qpos or qvel stops training (file, field);
                            # true: it is skipped with a warning (the split is drawn before; metrics count it)
  val_exocentric: null    # e.g. right: validate on another view (the authors' protocol; leaks the test view)
  val_frames_per_episode: 10
  cache_features: true    # frozen backbones: compute trunk features once, store them beside the data
  feature_stat_frames: 512  # training frames sampled for the per-channel feature statistics
  feature_batch: 64       # frames per trunk batch when building feature caches (on the training device)
  workers: 0              # DataLoader processes gathering batches (the batches are the same for any number)
  frame_source: cache     # live frames from an uncompressed uint8 copy beside the data (built once; as large
                          # as the raw frames) | episodes: read from the HDF5 files (no copy, slower)

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: ${paths.output_dir}/train/multirun
    # named by the swept keys and the method's identity (experiment, mechanism, task, seed) only:
    # constant overrides such as paths.data_dir=... are in the cell's config.yaml, not in its name
    subdir: ${vil_cell_dirname:}
  callbacks:
    swept_keys:
      _target_: vil.core.config.SweptKeys  # tells the jobs which keys the multirun sweeps
