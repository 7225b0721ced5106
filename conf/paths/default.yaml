# Every path the project writes: override with paths.data_dir=... / paths.output_dir=...
root_dir: ${oc.env:VIL_ROOT,.}
data_dir: ${paths.root_dir}/data
output_dir: ${paths.root_dir}/outputs
# Rig calibrations of your own: `python -m vil.calibrate rig=my_rig` writes calibration/my_rig.yaml
# under rigs_dir, never into the installed conf/; a run uses it as a config option beside the shipped
# rigs with `hydra.searchpath=[file://<rigs_dir>] calibration=my_rig` (vil.calibrate prints it).
rigs_dir: ${paths.root_dir}/rigs
