# Root config of `python -m vil.collect` (scripted demonstrations).
# Defaults order: the world (task, viewpoint), its data settings, where things go, then the preset,
# which overlays the scale (episodes, image size) last so it wins; `_self_` first so groups override it.
defaults:
  - hydra: vil           # conf/hydra/vil.yaml: the Hydra settings every entry point shares
  - _self_
  - task: transfer_cube
  - viewpoint: same
  - data: scripted
  - paths: default
  - preset: quick
  - override hydra/job_logging: disabled

verbose: false          # true: libraries' INFO lines (Lightning, torch, ...) and deprecation notes on the console

hydra:
  run:
    dir: ${paths.output_dir}/collect/${task.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.output_dir}/collect/multirun
    subdir: ${hydra.job.override_dirname}
