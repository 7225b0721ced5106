# Wrist cameras only, no exocentric input (Table I "ACT egocentric only").
defaults:
  - /backbone@egocentric: resnet18
  - _self_
name: ego_only
shared: false
exocentric: null
