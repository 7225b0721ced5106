# "Novel" test view: straight down from 0.8 m (ACT's original training camera).
name: top
position: [0.0, 0.6, 0.8]
target: [0.0, 0.6, 0.0]
fovy: 78
roll: 0
motion: null
