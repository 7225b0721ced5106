# A SLURM cluster through Hydra's submitit plugin: one GPU job per sweep cell.
#   python -m vil.sweep -m +sweep=table1 preset=paper seed=0,1,2 hydra/launcher=slurm \
#       hydra.launcher.partition=gpu hydra.launcher.timeout_min=600
# Every key of hydra-submitit-launcher's SlurmQueueConf can be overridden the same way
# (account, qos, constraint, mem_gb, array_parallelism, setup commands, ...).
defaults:
  - submitit_slurm

partition: gpu              # your cluster's GPU partition
# GPUs per job, one process each: DDP across them (and across nodes with `nodes`) follows the run's
# trainer.devices / trainer.num_nodes, so `trainer.devices=4 trainer.strategy=ddp` is the whole switch
gpus_per_node: ${trainer.devices}
tasks_per_node: ${trainer.devices}
nodes: ${trainer.num_nodes}
cpus_per_task: 8            # data loading + rendering for the evaluation
# host memory per job: the data module streams frames from disk, so a 480x640 cell's process tree
# peaked at 5.1 GiB whatever the episode count (5 or 50; experiments/bench/memory.json); x2 for the
# policy's host side, Lightning and rendering at evaluation: 12 a process (DDP on N GPUs:
# hydra.launcher.mem_gb=$((12 * N)))
mem_gb: 12
timeout_min: 720            # paper preset: 20k steps at 480x640 plus 3 x 20 rollouts
array_parallelism: 32       # cells running at once
# every job's files in one folder, named by job id (`<id>_0_log.out`, ...), as conf/hydra/launcher/local.yaml:
# with the plugin's `.submitit/%j` the launcher creates a job's folder only after sbatch has returned,
# and a job that starts first cannot open its log there (SLURM ends it FAILED, exit 0:53, no output)
submitit_folder: ${hydra.sweep.dir}/.submitit
