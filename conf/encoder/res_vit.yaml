# ResNet18 on the wrist, DINOv2 ViT-S/14 on the exocentric view (Table I "ACT res&vit").
defaults:
  - /backbone@egocentric: resnet18
  - /backbone@exocentric: vit_s
  - _self_
name: res_vit
shared: false
feature_stats: slot     # slot | pooled | none (see shared_resnet18.yaml); one trunk per camera: slot = pooled
