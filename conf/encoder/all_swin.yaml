# Swin-T on every camera (Table I "ACT all swin").
defaults:
  - /backbone@egocentric: swin_t
  - /backbone@exocentric: swin_t
  - _self_
name: all_swin
shared: false
feature_stats: slot     # slot | pooled | none (see shared_resnet18.yaml); one trunk per camera: slot = pooled
