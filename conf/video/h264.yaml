# Lossy H.264 without chroma subsampling (libx264, yuv444p, crf 15): about the size of LeRobot's AV1
# default at 96x128, and every frame >= 35 dB PSNR there (worst ~36 dB on the wrist camera), where
# 4:2:0 streams cannot reach 35 dB. A codec LeRobot itself writes (vcodec="h264").
name: h264
codec: libx264
pix_fmt: yuv444p
lossless: false
options:
  g: "2"
  crf: "15"
