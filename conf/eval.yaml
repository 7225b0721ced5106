# Root config of `python -m vil.eval run_dir=<run> viewpoints=[same,symmetric,novel]`.
# The run folder brings everything else (task, image size, policy). `viewpoints` lists evaluation
# conditions: option names of conf/viewpoint/ (same, symmetric, novel, orbit, wobble, ...), `grid`
# (every point of `grid` below, relative to the run's training view), one point at any offset
# (`grid/az+20`, `grid/el-10`, `grid/dist+0.1`, on the grid or not) or `parametric`: the ad-hoc view
# `viewpoint` below (conf/viewpoint/parametric.yaml), set from the command line:
#   viewpoints=[parametric] viewpoint.azimuth=-50 viewpoint.elevation=40 viewpoint.distance=1.1
# which lands in eval/parametric_az-50_el40_d1.1/ (labelled by its pose; `viewpoint=<option>` starts
# from another conf/viewpoint option instead). `viewpoint` is used by `parametric` only.
# Results: <run_dir>/eval/<condition>/metrics.json (+ videos/), grid: eval/grid/<point>/ plus
# eval/grid/summary.json and grid.png; checkpoint!=final puts everything under eval/<checkpoint>/.
# A condition whose metrics.json already holds the same protocol is skipped (overwrite=true redoes it).
# A policy from another Python environment (a LeRobot checkpoint) is evaluated instead of a run when
# `policy_server.checkpoint` is set and `run_dir` is not (vil.evaluate.served; README, "LeRobot policies"):
#   python -m vil.eval policy_server.checkpoint=<.../checkpoints/last/pretrained_model> policy_server.name=lerobot_act \
#       'viewpoints=[same,symmetric,novel]'
# results: <paths.output_dir>/served/<policy_server.name>/eval/<condition>/metrics.json, same fields.
defaults:
  - hydra: vil           # conf/hydra/vil.yaml: the Hydra settings every entry point shares
  - _self_
  - paths: default
  - viewpoint: parametric   # the ad-hoc view of the condition `parametric`

run_dir: ???             # the vil run; left unset for a served policy (policy_server below)
checkpoint: final        # final | last | best (best = lowest validation L1 on the training cameras)
viewpoints: [same]
n_trials: 20             # the paper: 20 trials per view and seed
seed: 1000               # evaluation seeds seed, seed+1, ...: the same initial states for every method and view
query_every: null        # null: the policy's own (ACT: 35 of each 100-chunk, the authors' sim protocol; DP: 48)
temporal_ensemble: false # ACT's alternative: query every step, exp(-0.01 i) weights
max_steps: null          # null: the task's eval_len (cube 400, insertion 400; the authors used 700)
videos: 2                # the first trials per condition also written as mp4 (exocentric | wrist views)
video_stride: 2          # render every 2nd step for videos (25 fps); the policy still sees query steps only
grid:                    # offsets from the training view (the evaluation issue's grid)
  azimuth: [-90, -60, -45, -30, -15, 0, 15, 30, 45, 60, 90]
  elevation: [-15, 15]
  distance: [-0.2, 0.2]  # fractions of the training view's distance
appearance: robot        # how the arms look at test time (robot | handheld); not robot: eval/<look>-look/...
ablate: []               # feature ablation: camera slots (or `exocentric`) whose frozen trunk features are
                         # replaced by their training mean at every query; results under eval/ablate-<slots>/
blind: []               # exocentric-blind probe (vil and served policies alike): camera slots (or `exocentric`)
                         # shown, at every query, the frame their camera saw at the start of the episode of
                         # seed + 10007 (another cube position); results under eval/blind-<slots>/
tag: null                # a protocol variant beside the default: results under eval/<tag>/ (e.g. max_steps=700
                         # tag=steps700 keeps the 400-step results of eval/ and adds the authors' 700)
overwrite: false
trust_pickle: false      # true: also load a policy.pt / checkpoint that needs unpickling (an old or foreign
                         # file): unpickling runs whatever code the file holds, so only for files you trust
workers: 0               # 0: episodes one after another in this process; N: N simulations in worker
                         # processes, one batched policy query per control step across them (threads=1 then)
device: null             # where the policy runs: null = cuda when available, else cpu (rendering stays on MuJoCo's side)
exact: false             # workers > 0: query one row at a time, bit-identical to workers=0 (batched kernels
                         # differ from batch-1 ones in the last bits; outcomes agree either way)
threads: ${oc.decode:${oc.env:VIL_THREADS,2}}  # torch threads (env VIL_THREADS, else 2)
policy_server:           # a policy served from another environment over a pipe (vil/evaluate/policy_server.py)
  checkpoint: null       # lerobot: a pretrained_model folder (config.json, model.safetensors, processors);
                         # replay: a (T, A) .npy of actions
  name: lerobot          # its folder <paths.output_dir>/served/<name>/ and its label in results and tables
  policy: lerobot        # what the server runs: lerobot | zero | replay (zero, replay: plumbing without lerobot)
  python: ${paths.root_dir}/.venv-lerobot/bin/python   # the interpreter of the environment that holds it
                         # (lerobot 0.4.4: make lerobot-venv)
  dataset: null          # the LeRobotDataset it was trained on (null: its train_config.json's dataset.root);
                         # a vil export, whose info.json names the task, training view, image size, cameras
  cameras: null          # vil camera -> the policy's image key, e.g. {left: observation.images.cam_high};
                         # null: the export's own mapping (observation.images.<camera>)
  device: cpu            # where the server runs the policy (cpu | cuda)
  start_timeout: 300     # seconds for the server to load the policy (importing lerobot takes ~10 s)
  step_timeout: 60       # seconds for one action (the server is stopped past it)
verbose: false          # true: libraries' INFO lines (Lightning, torch, ...) and deprecation notes on the console
progress: true

hydra:
  run:
    dir: ${oc.select:run_dir,${paths.output_dir}/served/${policy_server.name}}/eval
