# Background propagation for a static camera (the paper's E2FGVI is not bundled; with a fixed camera
# the background's flow is zero): a masked pixel takes the median of its last `history` background
# observations, else its last one (if at most `max_age` frames old; null: any age), else `fallback`.
_target_: vil.align.inpaint.TemporalInpainter
kind: temporal
fallback: telea   # telea | ns | mean
radius: 3
history: 9
max_age: null
