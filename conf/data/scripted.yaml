# Scripted demonstrations (ACT's record-by-replay protocol).
name: scripted_${viewpoint.name}_${data.height}x${data.width}
num_episodes: 50
seed_offset: 0          # episode i uses seed seed_offset + i (evaluation uses 1000+)
height: 96
width: 128
codec: gzip             # gzip (lossless, ACT-readable) | lzf | jpeg (act-plus-plus compress layout)
extra_cameras: []       # record more views beside the training ones, e.g. [right, top]
train_views: []         # extra exocentric *training* views (offsets, e.g. [az-30]); see data/multiview.yaml
shadows: false          # software rendering: shadows cost ~3x per frame
multisample: 4          # MSAA samples (gym-aloha's scene value); 0 halves render time, aliases edges
appearance: robot       # how the arms look: robot | handheld (data/handheld_look.yaml)
weld_torquescale: 20.0  # MuJoCo >= 3 mocap-weld fix of the scripting model (vil/sim/assets.py)
workers: 2
script: {}              # scripted-policy keyword overrides, e.g. {lift_right: 0.00715, insert_x: 0.05} = ACT's insertion
dir: ${paths.data_dir}/${task.name}/${data.name}
shrink: false           # a rerun asking fewer episodes than the folder holds rewrites the manifest to list
                        # only data.num_episodes (the files beyond stay on disk); refused unless true
