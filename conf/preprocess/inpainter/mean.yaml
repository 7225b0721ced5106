# Every masked pixel gets the mean colour of the unmasked ones: the baseline an inpainter must beat.
_target_: vil.align.inpaint.MeanFill
kind: mean
