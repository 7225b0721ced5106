# Wrist cameras only, no exocentric input (Table I "ACT egocentric only").
defaults:
  - /backbone@egocentric: resnet18
  - _self_
name: ego_only
shared: false
feature_stats: slot     # slot | pooled | none (see shared_resnet18.yaml); one trunk per camera: slot = pooled
exocentric: null
