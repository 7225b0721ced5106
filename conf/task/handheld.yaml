# Real handheld demonstrations (vil.hardware.recorder): one gripper, its wrist camera + one exocentric
# camera. Not a simulated task: training works, simulated evaluation does not apply.
name: handheld
sim: false
egocentric: [wrist]
episode_len: null
eval_len: null
