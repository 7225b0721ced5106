# One ResNet18 per camera, wrist and exocentric alike (Diffusion Policy's observation encoder).
defaults:
  - /backbone@egocentric: resnet18
  - /backbone@exocentric: resnet18
  - _self_
name: resnet18
shared: false
feature_stats: slot     # slot | pooled | none (see shared_resnet18.yaml); one trunk per camera: slot = pooled
