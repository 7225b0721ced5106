# A dataset imported from a LeRobotDataset (python -m vil.export format=vil; conf/format/vil.yaml):
#   python -m vil.export format=vil format.source=<LeRobotDataset root> data=lerobot [data.name=aloha]
#   python -m vil.train data=lerobot [data.name=aloha] experiment=vil
# Set data.height / data.width to the imported images' size where a mechanism needs it (plucker).
defaults:
  - scripted
  - _self_

name: lerobot           # the imported dataset's folder under data/<task>/ (one per import: an import
                        # into a folder holding another dataset is refused)
