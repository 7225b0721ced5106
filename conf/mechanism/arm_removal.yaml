# @package _global_
# Robustness mechanism 6, added after the pre-registration (experiments/robustness/README.md): the
# arm removed from the exocentric image and the hole inpainted (the paper's visual alignment with the
# simulation's ground-truth masks, conf/preprocess/inpaint_sim.yaml), offline on the data and online
# at every query. Privileged in simulation; a real rig takes the masks from SAM2 (preprocess=inpaint_sam2).
defaults:
  - override /preprocess: inpaint_sim
mechanism:
  name: arm_removal
  tag: +arm_removal
