# "Symmetric" test view: the mirror image of `left` in x.
name: right
position: [0.2, 0.0, 0.6]
target: [0.0, 0.6, 0.0]
fovy: 78
roll: 0
motion: null
