"""Recorded data below the models: episode files, collection, a dataset's shape and split, the frame
cache and the readers that serve frames by row, multi-view slots, and LeRobotDataset folders."""
