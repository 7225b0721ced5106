# Example handheld rig (REPLACE the numbers with your own: python -m vil.calibrate writes this file).
# Exocentric camera: Intel RealSense D435i colour stream at 640x480 (factory intrinsics order of magnitude).
name: d435i_rig
gripper:
  stroke: 0.085           # Robotiq 2F-85: 85 mm
  speed_limit: 0.1        # m/s, the Robotiq's maximum jaw speed
trigger:                  # GP2Y0A51SK0F raw ADC counts (10-bit) with the trigger released / pulled
  open_reading: 212.0
  closed_reading: 655.0
camera:
  width: 640
  height: 480
  fx: 615.0
  fy: 615.0
  cx: 320.0
  cy: 240.0
  dist: [0.0, 0.0, 0.0, 0.0, 0.0]
marker:
  dictionary: DICT_4X4_50
  id: 7
  size: 0.040             # m, the printed black square
  to_tcp_xyz: [0.0, -0.045, 0.160]   # marker frame -> fingertip midpoint (m), from the CAD model
  to_tcp_rpy_deg: [0.0, 0.0, 0.0]
wrist_camera:             # the gripper's D435i, whose trajectory ORB-SLAM3 writes (camera frame: x right,
                          # y down, z forward) -> the TCP. Example mount: the optical centre 15 cm behind
                          # and 6 cm above the fingertip midpoint, pitched 20 deg down towards it. REPLACE
                          # with your mount's CAD values or a hand-eye calibration.
  to_tcp_xyz: [0.0, 0.060, 0.150]    # m, the TCP in the camera frame
  to_tcp_rpy_deg: [-20.0, 0.0, 0.0]  # deg, extrinsic xyz: the TCP axes in the camera frame
