# "Same" view: the authors' training camera `left`, 0.87 m from the table centre, 43.5° down.
name: left
position: [-0.2, 0.0, 0.6]
target: [0.0, 0.6, 0.0]
fovy: 78
roll: 0
motion: null
