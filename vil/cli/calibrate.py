"""`vil calibrate rig=<name> source=<port|log file> [seconds=2] [baud=115200] [out=...]`
(= `python -m vil.calibrate`): records the trigger's open and closed readings (a serial port or a
recorded log) and writes the rig's calibration file; every input is checked before a port is opened
or a file written (vil.hardware.trigger_calibration.run_calibrate)."""

from __future__ import annotations

from omegaconf import DictConfig

from vil.core.errors import hydra_entry
from vil.hardware.trigger_calibration import run_calibrate


@hydra_entry("calibrate")
def main(cfg: DictConfig) -> None:
    run_calibrate(cfg)


if __name__ == "__main__":
    main()
