# ACT's original encoder: one ResNet18 shared by every camera (wrist + exocentric).
defaults:
  - /backbone@egocentric: resnet18
  - /backbone@exocentric: resnet18
  - _self_
name: shared_resnet18
shared: true
