# ACT's bimanual insertion: each arm grasps one object and the peg goes into the socket.
# Training cameras (the VIL authors' code: ['wrist', 'wrist2', 'left']): both wrists + the exocentric
# viewpoint. Evaluated for 400 steps by default (the authors: 700).
name: insertion
egocentric: [wrist, wrist2]
episode_len: 400
eval_len: 400           # the authors evaluate for 700 steps: task.eval_len=700
