# Root config of `python -m vil.export format=lerobot|vil` (vil.data.lerobot: LeRobotDataset v3.0).
# Defaults order: the world whose data it is (task, viewpoint: the cameras' roles), the vil dataset
# (data.dir: what an export reads and an import writes), where things go, the preset (it sizes the
# data folder's name, as for collect and train), then the format and its video encoding, which use
# all of these; `_self_` first so groups override it.
defaults:
  - hydra: vil           # conf/hydra/vil.yaml: the Hydra settings every entry point shares
  - _self_
  - task: transfer_cube
  - viewpoint: same
  - data: scripted
  - paths: default
  - preset: quick
  - format: lerobot
  - video: lossless
  - override hydra/job_logging: disabled

verbose: false          # true: libraries' INFO lines on the console
progress: true          # a progress bar per dataset

hydra:
  run:
    dir: ${paths.output_dir}/export/${now:%Y-%m-%d_%H-%M-%S}
