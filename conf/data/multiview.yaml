# Multi-viewpoint demonstrations (the paper's future work; the non-zero-shot upper bound):
# the training view plus extra exocentric views, none within 15 deg of a test view.
#   python -m vil.collect data=multiview && python -m vil.train experiment=act data=multiview
defaults:
  - scripted
  - _self_

name: multiview_${viewpoint.name}_${data.height}x${data.width}
train_views: [az-60, az-30, el+20]   # offsets from the training view (labels as in the eval grid)
test_views: [symmetric, novel]       # conf/viewpoint options the training views must stay away from
min_test_separation_deg: 15
