# ACT's original encoder: one ResNet18 shared by every camera (wrist + exocentric).
defaults:
  - /backbone@egocentric: resnet18
  - /backbone@exocentric: resnet18
  - _self_
name: shared_resnet18
shared: true
# per-channel standardisation of each camera's trunk features: slot (its own statistics) | pooled (over
# every camera of the shared trunk) | none (raw features, as LeRobot's ACT)
feature_stats: slot
