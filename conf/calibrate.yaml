# Root config of `python -m vil.calibrate rig=my_rig source=/dev/ttyACM0` (or source=<recorded log>).
defaults:
  - hydra: vil           # conf/hydra/vil.yaml: the Hydra settings every entry point shares
  - _self_
  - paths: default
  - override hydra/job_logging: none     # writes only the rig file (and log_out), no Hydra log files
  - override hydra/hydra_logging: none
# Every value is checked before a port is opened or a file is written (vil.calibrate.check_inputs).
rig: ???          # the rig's name, a plain file stem ([A-Za-z0-9_-], e.g. my_rig): writes
                  # <paths.rigs_dir>/calibration/<rig>.yaml unless `out` is given
source: ???       # an existing log file with '# mark open' / '# mark closed', a serial device
                  # (/dev/ttyACM0, COM3) or a pyserial URL (loop://); a missing file is refused
base: null        # a rig to copy the other fields from (default: the rig's own file, a shipped rig of
                  # that name (conf/calibration/), else `sim`)
seconds: 2.0      # recording time per state, s, in [0.5, 60]
baud: 115200      # one of the standard rates (vil.calibrate.STANDARD_BAUDS: 1200 ... 2000000)
log_out: null     # keep the raw serial lines here (written atomically, kept even if calibration fails)
out: null         # the rig file to write (default <paths.rigs_dir>/calibration/<rig>.yaml; atomically)

verbose: false          # true: libraries' INFO lines (Lightning, torch, ...) and deprecation notes on the console

hydra:
  run:
    dir: .
