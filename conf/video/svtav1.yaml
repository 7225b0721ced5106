# LeRobot's own default (lerobot 0.4.4 video_utils.py: libsvtav1, yuv420p, g 2, crf 30, preset 12).
# Lossy, and 4:2:0 chroma subsampling alone caps small images: at 96x128 the wrist camera's worst frame
# is ~29 dB PSNR (median ~36), below the 35 dB that `video=h264` keeps (experiments/bench/lerobot.json).
# Choose it for LeRobot-hub-style files; choose `lossless` or `h264` to train on them.
name: svtav1
codec: libsvtav1
pix_fmt: yuv420p
lossless: false
options:
  g: "2"
  crf: "30"
  preset: "12"
