# view_stable with one colour per task object: insertion's peg and socket told apart (robustness
# mechanism `view_stable_objects`, experiments/robustness/ R11). The only change from view_stable is
# that socket pixels also light the table channel (B): peg G, socket G+B, table B, gripper R; on the
# cube (one object, `box` in G) the input is view_stable's, pixel for pixel. Privileged in simulation.
name: view_stable_objects
kind: masks
cameras: exocentric
palette:
  gripper: [255, 0, 0]
  box: [0, 255, 0]
  peg: [0, 255, 0]
  socket: [0, 255, 255]
  table: [0, 0, 255]
