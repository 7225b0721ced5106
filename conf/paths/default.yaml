# Every path the project writes: override with paths.data_dir=... / paths.output_dir=...
root_dir: ${oc.env:VIL_ROOT,.}
data_dir: ${paths.root_dir}/data
output_dir: ${paths.root_dir}/outputs
