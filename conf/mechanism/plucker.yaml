# @package _global_
# Robustness mechanism 3 (experiments/robustness/): camera-pose conditioning. The exocentric tokens get
# a learned projection of their per-cell Plücker rays (vil/models/plucker.py); the pose comes from the
# recorded camera path in training and from the simulator at test time (a real rig: extrinsics).
mechanism:
  name: plucker
  tag: +plucker
encoder:
  plucker: true
