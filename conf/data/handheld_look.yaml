# Scripted demonstrations with the "handheld" look: the arms re-coloured as a sleeve and a hand, the
# robot base gone, gripper and fingers identical (vil.sim.env.APPEARANCES). The simulated counterpart
# of demonstrations recorded with the handheld gripper, evaluated later on the robot's look.
#   python -m vil.collect data=handheld_look && python -m vil.train data=handheld_look [preprocess=inpaint_sim]
defaults:
  - scripted
  - _self_

name: scripted_handheld-look_${viewpoint.name}_${data.height}x${data.width}
appearance: handheld
