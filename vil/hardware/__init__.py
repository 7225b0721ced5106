"""The handheld gripper's host side: calibration, trigger logs, time sync, tracking, actions, limits."""
