# Sweep cells as local processes through Hydra's submitit plugin (submitit's job files, timeouts and
# pickled results, as on SLURM, but on this machine):
#   python -m vil.sweep -m +sweep=table1 hydra/launcher=local
# The plugin's own `submitit_local` puts each job's files in `.submitit/<job id>/`, a folder the
# launching process creates only after it has started the job's controller; a controller that opens
# its log first dies without output ("has not produced any output (state: FINISHED)"). That race
# failed tests/test_sweep.py's two-cell sweep in 4 of 4 full test-suite runs (CI one of them) on 2-core
# machines. One folder for every job closes it: submitit names each file by its job id
# (`<id>_0_log.out`, `<id>_submitted.pkl`, ...), so jobs still do not share a file.
defaults:
  - submitit_local

submitit_folder: ${hydra.sweep.dir}/.submitit
timeout_min: 1440           # a quick cell takes ~1 h on one core; the plugin's default (60) would cut it
