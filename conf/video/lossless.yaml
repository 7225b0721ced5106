# Lossless H.264 in RGB (libx264rgb, qp 0, High 4:4:4 Predictive): every frame decodes to the recorded
# pixels bit for bit, with LeRobot's decoders too (torchcodec and PyAV; `make lerobot-check`), so a
# policy trained on an exported-and-imported dataset sees exactly what the source held. The default:
# exactness is the point of a format conversion, and at vil's image sizes the cost is small (96x128:
# ~4.3 kB/frame, ~1.7x the gzip episode files). Browsers do not play RGB H.264 (LeRobot's web viewer).
name: lossless
codec: libx264rgb
pix_fmt: rgb24      # the stream is stored as gbrp (planar RGB): no RGB -> YUV rounding
lossless: true
options:
  qp: "0"
  g: "2"            # a keyframe every 2 frames, as LeRobot writes: random access decodes <= 2 frames
