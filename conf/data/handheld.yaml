# Handheld demonstrations written by vil.hardware.recorder (relative end-effector actions + gripper).
#   python -m vil.train task=handheld viewpoint=handheld_exo data=handheld calibration=my_rig experiment=vil
defaults:
  - scripted
  - _self_

rig: ${calibration.name}   # the rig that recorded the data: calibration=<rig>
name: handheld_${data.rig}
dir: ${paths.data_dir}/handheld/${data.name}
height: 96
width: 128
