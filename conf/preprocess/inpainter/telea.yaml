# OpenCV's fast-marching inpainting (Telea 2004), frame by frame; `radius`: the neighbourhood in pixels.
_target_: vil.align.inpaint.OpenCVInpainter
kind: telea
radius: 3
