# OpenCV's Navier-Stokes inpainting (Bertalmio 2001), frame by frame.
_target_: vil.align.inpaint.OpenCVInpainter
kind: ns
radius: 3
