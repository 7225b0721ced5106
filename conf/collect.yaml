# Root config of `python -m vil.collect` (scripted demonstrations).
# Defaults order: the world (task, viewpoint), its data settings, where things go, then the preset,
# which overlays the scale (episodes, image size) last so it wins; `_self_` first so groups override it.
defaults:
  - _self_
  - task: transfer_cube
  - viewpoint: same
  - data: scripted
  - paths: default
  - preset: quick
  - override hydra/job_logging: disabled

verbose: false          # true: libraries' INFO lines (Lightning, torch, ...) and deprecation notes on the console

hydra:
  job:
    chdir: false
  run:
    dir: ${paths.output_dir}/collect/${task.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.output_dir}/collect/multirun
    subdir: ${hydra.job.override_dirname}
  output_subdir: null
