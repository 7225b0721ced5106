# Swin-T on every camera (Table I "ACT all swin").
defaults:
  - /backbone@egocentric: swin_t
  - /backbone@exocentric: swin_t
  - _self_
name: all_swin
shared: false
