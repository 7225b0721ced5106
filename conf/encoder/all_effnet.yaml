# EfficientNet-Lite0 on every camera (experiments/pretrained/: the pretrained-everywhere overlay).
defaults:
  - /backbone@egocentric: effnet_lite0
  - /backbone@exocentric: effnet_lite0
  - _self_
name: all_effnet
shared: false
feature_stats: slot     # slot | pooled | none (see shared_resnet18.yaml); one trunk per camera: slot = pooled
