# ResNet18 on the wrist, DINOv2 ViT-S/14 on the exocentric view (Table I "ACT res&vit").
defaults:
  - /backbone@egocentric: resnet18
  - /backbone@exocentric: vit_s
  - _self_
name: res_vit
shared: false
