# The handheld rig's fixed exocentric camera (a real camera: no simulated pose).
name: exo
real: true   # no simulated pose: simulation and evaluation refuse it
description: exocentric RealSense of the handheld rig (its intrinsics are in conf/calibration/<rig>.yaml)
