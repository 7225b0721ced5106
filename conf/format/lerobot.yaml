# vil episodes -> a LeRobotDataset v3.0 folder (lerobot 0.4.x reads it: LeRobotDataset(repo_id, root=out)).
#   python -m vil.export format=lerobot task=insertion [data=multiview] [video=svtav1]
# The keys are vil.data.lerobot.export_lerobot's arguments.
_target_: vil.data.lerobot.export_lerobot
source: ${data.dir}     # the vil dataset (episode files + manifest.json)
out: ${paths.data_dir}/lerobot/${task.name}/${data.name}-${video.name}   # the LeRobotDataset root (new folder)
repo_id: vil/${task.name}_${data.name}
video: ${video}         # how every camera is encoded: conf/video/<name>.yaml
cameras: null           # vil camera -> LeRobot key, e.g. {left: observation.images.cam_high}; null:
                        # observation.images.<camera> for every camera (LeRobot's ALOHA naming)
egocentric: ${task.egocentric}   # recorded as each camera's role in info.json (the others: exocentric)
task_text: null         # the episodes' task string (LeRobot's `task`); null: the vil task name
robot_type: aloha
dtype: float32          # float32 (LeRobot's ALOHA datasets: the float64 source rounded, |error| <= 2^-24
                        # relative) | float64 (bit-exact back through vil's import; LeRobot's reader
                        # returns float32 either way: torch.tensor of the column's Python floats)
chunks_size: 1000       # LeRobot's defaults (datasets/utils.py): files per chunk folder, and the size
data_files_size_in_mb: 100   # at which a data / video file is closed and the next one begun
video_files_size_in_mb: 200
