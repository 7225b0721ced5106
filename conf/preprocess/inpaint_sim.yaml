# Visual alignment with the simulation's ground-truth segmentation: the arm is removed, the gripper
# and fingers kept (the paper's rule), the hole inpainted. Applied offline to the training data
# (stored under <dataset>/aligned/) and online to every query frame of an evaluation, same code.
# Other parts: preprocess/inpainter=mean|telea|ns|temporal (conf/preprocess/inpainter/).
defaults:
  - segmenter: sim
  - inpainter: telea
  - _self_

name: inpaint_sim
cameras: exocentric     # exocentric: the exocentric slot only (the paper); all: wrist cameras too
work_size: [240, 320]   # the paper's inpainting size; smaller frames are processed at their own size
dilate: 1               # mask dilation in working pixels: anti-aliased edges carry the arm's colour
min_fraction: 0.0001    # below: nothing found, the frame passes through (counted)
max_fraction: 0.6       # above: segmentation failed, the frame passes through (counted)
