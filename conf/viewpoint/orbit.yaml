# Dynamic camera: the training view orbiting ±30° in azimuth over an episode (one full period = 400 steps).
name: orbit
position: [-0.2, 0.0, 0.6]
target: [0.0, 0.6, 0.0]
fovy: 78
roll: 0
motion:
  kind: orbit
  amplitude: 30.0
  period: 400
