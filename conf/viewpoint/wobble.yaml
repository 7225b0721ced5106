# Dynamic camera: a seeded hand-held wobble around the training view (the simulated arrange-cup test).
name: wobble
position: [-0.2, 0.0, 0.6]
target: [0.0, 0.6, 0.0]
fovy: 78
roll: 0
motion:
  kind: wobble
  seed: 0
  azimuth_std: 5.0
  elevation_std: 3.0
  roll_std: 2.0
  distance_std: 0.03
  target_std: 0.01
  max_hz: 0.5
