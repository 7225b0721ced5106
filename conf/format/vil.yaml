# A LeRobotDataset v3.0 folder -> vil episodes in data.dir, which `python -m vil.train` then reads:
#   python -m vil.export format=vil format.source=outputs/lerobot/aloha data=lerobot data.name=aloha \
#     'format.cameras={wrist: observation.images.cam_left_wrist, left: observation.images.cam_high}'
#   python -m vil.train data=lerobot data.name=aloha
# The keys are vil.data.lerobot.import_lerobot's arguments.
_target_: vil.data.lerobot.import_lerobot
source: ???             # the LeRobotDataset root (the folder holding meta/info.json)
out: ${data.dir}        # the vil dataset written (a new folder)
cameras: null           # vil camera -> LeRobot key: which stream becomes which camera, and so which role
                        # (the cameras named in task.egocentric are egocentric, viewpoint.name's is the
                        # exocentric one); null: every observation.images.<name> as camera <name>
                        # (a dataset exported by vil comes back with its own names)
egocentric: ${task.egocentric}   # cameras the import must deliver (an unmapped role is an error)
exocentric: ${viewpoint.name}
codec: ${data.codec}    # image codec of the episode files (vil.data.episode.CODECS)
