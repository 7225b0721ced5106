# ACT's bimanual transfer cube: the right arm picks the cube and hands it to the left.
# Training cameras (the VIL authors' code: ['wrist', 'left']): wrist + the exocentric viewpoint.
name: transfer_cube
egocentric: [wrist]
episode_len: 400
eval_len: 400
