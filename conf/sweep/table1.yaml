# @package _global_
# Table I as a Hydra multirun: experiment x task x seed; every cell trains, then evaluates each
# condition, and records <sweep dir>/<cell>/result.json. At the end a callback writes the table.
#   python -m vil.sweep -m +sweep=table1                      # quick preset, seed 0, serial
#   python -m vil.sweep -m +sweep=table1 seed=0,1,2 preset=paper hydra/launcher=slurm
#   python -m vil.sweep -m +sweep=table1 hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1
# Cell folders are named by the swept keys and the method's identity (not job numbers, not constant
# overrides), so rerunning the same command skips finished cells, resumes interrupted ones and
# retries failed ones.
sweep:
  name: table1
  conditions: [same, symmetric, novel]  # any vil.eval condition: add grid, orbit, wobble
  n_trials: ${oc.select:preset_eval.n_trials,20}     # the paper: 20 trials per view and seed
  eval_seed: 1000
  max_steps: ${oc.select:preset_eval.max_steps,null}  # null: the task's eval_len
  videos: ${oc.select:preset_eval.videos,1}           # mp4 of the first trial per condition
  grid: null            # null: vil.eval's default grid (used only when `grid` is a condition)
  eval_workers: 0       # vil.eval's `workers`: simulations stepped in parallel processes (outcomes unchanged)
  horizons:             # also evaluated at these episode lengths, per task (<cell>/eval/steps<N>/, result.json
    insertion: [700]    # `eval_at`): the authors evaluate insertion for 700 steps; the table's figure stays eval_len's
  # the methods' labels in tables, as the paper labels them (a sweep that extends this one adds its
  # own rows' labels); a method without a label keeps its name
  labels:
    act: ACT
    dp: DP
    act_res18_res50: ACT res18&50
    act_res_vit: ACT res&vit
    act_all_swin: ACT all-swin
    vil: VIL res&swin
    act_ego_only: ACT ego-only
  # the table of a folder of this sweep (vil.table reads it from this file's composition: the callback
  # below, `python -m vil.table --layout table1`): <stem>.md / .csv / .tex / .json / .png
  table:
    stem: table1
    title: Table I (reproduction)
    rows: null           # null: the experiments hydra.sweeper.params sweeps below, in its order
    others: ["*"]        # other methods the folders hold that are rows too (fnmatch patterns): all
    tasks: [transfer_cube, insertion]   # null: the tasks the folders hold
    comparisons:         # paired, a vs b: the pre-registered ones (experiments/table1/README.md)
      - [dp, act]
      - [act_res18_res50, act]
      - [act_res_vit, act]
      - [act_all_swin, act]
      - [vil, act]
      - [act_ego_only, act]
      - [vil, act_all_swin]
    compute: true        # a section with each cell's own record of its compute

run_dir: ${hydra:sweep.dir}/${hydra:sweep.subdir}

hydra:
  sweep:
    dir: ${paths.output_dir}/sweeps/${sweep.name}_${preset_name}${train_recipe.tag}
    subdir: ${vil_cell_dirname:}  # swept keys + experiment/mechanism/task/seed (vil.core.config.cell_dirname)
  job:
    config:
      override_dirname:
        # what names a cell: its identity overrides; run-time knobs do not move it
        exclude_keys: [sweep, preset, threads, resume, paths.root_dir, paths.output_dir, trainer.progress,
                       sweep.n_trials, sweep.videos, sweep.conditions, sweep.max_steps, sweep.eval_workers, sweep.horizons,
                       hydra.launcher.n_jobs]
  sweeper:
    params:
      experiment: act,dp,act_res18_res50,act_res_vit,act_all_swin,vil,act_ego_only
      task: transfer_cube,insertion
      seed: "0"
  callbacks:
    table1:
      _target_: vil.table.TableCallback
