# The simulation's own rig: the ALOHA puppet gripper. vil.sim takes its finger positions from here
# (a two-point calibration itself: command 1 = finger_open, command 0 = finger_closed).
name: sim
gripper:
  stroke: 0.0791          # 2 x (finger_open - finger_closed): the jaw opening range (m)
  speed_limit: 0.1        # the paper's Robotiq 2F-85 limit (m/s), used by the gripper smoother
  finger_open: 0.05800
  finger_closed: 0.01844
