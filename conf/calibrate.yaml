# Root config of `python -m vil.calibrate rig=my_rig source=/dev/ttyACM0` (or source=<recorded log>).
defaults:
  - _self_
  - override hydra/job_logging: none     # writes only the rig file (and log_out), no Hydra log files
  - override hydra/hydra_logging: none
rig: ???          # the rig's name: writes conf/calibration/<rig>.yaml unless `out` is given
source: ???       # serial port / pyserial URL, or a log file with '# mark open' / '# mark closed'
base: null        # a rig to copy the other fields from (default: the rig's own file, else `sim`)
seconds: 2.0      # recording time per state
baud: 115200
log_out: null     # keep the raw serial lines here
out: null

hydra:
  run:
    dir: .
  output_subdir: null
