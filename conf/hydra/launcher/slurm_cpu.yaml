# A SLURM cluster's CPU nodes through Hydra's submitit plugin: one job per sweep cell, no GPU asked for.
#   python -m vil.sweep -m +sweep=table1 hydra/launcher=slurm_cpu threads=4
#   python -m vil.sweep -m +sweep=table1 hydra/launcher=slurm_cpu hydra.launcher.partition=cpu threads=1
# `make slurm-check` sweeps through it on a one-node cluster of this host (experiments/slurm/). Every
# key of conf/hydra/launcher/slurm.yaml (hydra-submitit-launcher's SlurmQueueConf) is overridable here too.
defaults:
  - slurm

partition: null             # the cluster's default partition; hydra.launcher.partition=<name> for another
gpus_per_node: null         # no --gpus-per-node: a CPU node has none to give
# one task per training process (trainer.devices=2 trainer.accelerator=cpu trainer.strategy=ddp: two
# tasks on gloo, as slurm.yaml's GPU jobs), each with the cores its torch threads use
cpus_per_task: ${threads}
# host memory per job: a quick act cell held 1.7 GB resident while training and 1.3 GB while evaluating
# (ps, on a 2-core CPU machine), smoke cells peaked at 0.6-1.3 GB (sacct MaxRSS, make slurm-check):
# 4 GB leaves room (a job's whole: DDP on N tasks, hydra.launcher.mem_gb=$((4 * N))). 480x640 images:
# conf/hydra/launcher/slurm.yaml's 12 a process (experiments/bench/memory.json)
mem_gb: 4
timeout_min: 1440           # a quick cell takes ~1 h on one core (conf/hydra/launcher/local.yaml)
