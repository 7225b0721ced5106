# The paper's VIL encoder: ResNet18 per wrist camera (fine detail), Swin-T on the exocentric view.
defaults:
  - /backbone@egocentric: resnet18
  - /backbone@exocentric: swin_t
  - _self_
name: hybrid
shared: false
feature_stats: slot     # slot | pooled | none (see shared_resnet18.yaml); one trunk per camera: slot = pooled
