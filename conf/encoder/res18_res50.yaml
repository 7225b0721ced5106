# ResNet18 on the wrist, ResNet50 on the exocentric view (Table I "ACT res18&50").
defaults:
  - /backbone@egocentric: resnet18
  - /backbone@exocentric: resnet50
  - _self_
name: res18_res50
shared: false
feature_stats: slot     # slot | pooled | none (see shared_resnet18.yaml); one trunk per camera: slot = pooled
