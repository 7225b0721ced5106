# The exocentric frame replaced by its segmentation masks (R gripper, G objects, B table): robustness
# mechanism 4 (experiments/robustness/, `mechanism=view_stable`). Privileged in simulation (MuJoCo's
# segmentation render); on a real rig the masks would come from the SAM2 module (inpaint_sam2's).
name: view_stable
kind: masks
cameras: exocentric
channels: [gripper, object, table]
