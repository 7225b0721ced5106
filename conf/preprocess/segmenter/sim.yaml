# The simulation's ground truth: the pixels whose MuJoCo class is in `remove` (the paper's rule: the
# arm goes, the gripper and fingers stay). Privileged: needs the class map of the same frame.
_target_: vil.align.segment.SimSegmenter
kind: sim
remove: [arm]
