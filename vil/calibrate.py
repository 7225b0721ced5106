"""`python -m vil.calibrate rig=<name> source=<port|log file> [seconds=2] [out=...]`

Records the trigger's open and closed readings (from a serial port or a recorded log) and writes
the rig's calibration file, by default `conf/calibration/<rig>.yaml` (other fields kept).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import hydra
from omegaconf import DictConfig

from vil.config import CONF_DIR


def run_calibrate(cfg: DictConfig) -> Path:
    from vil.hardware.calibrate import calibrate_rig, record_from_serial
    from vil.hardware.calibration import load_calibration

    src = str(cfg.source)
    own = CONF_DIR / "calibration" / f"{cfg.rig}.yaml"
    base = replace(load_calibration(str(cfg.base or (cfg.rig if own.exists() else "sim"))), name=str(cfg.rig))
    if Path(src).is_file():
        log = src
    else:
        log_path = Path(cfg.log_out) if cfg.log_out else None
        log = record_from_serial(src, float(cfg.seconds), int(cfg.baud), log_path=log_path)
    rig = calibrate_rig(base, log)
    out = Path(cfg.out) if cfg.out else CONF_DIR / "calibration" / f"{cfg.rig}.yaml"
    rig.save(out)
    t = rig.trigger
    print(f"rig {rig.name}: open {t.open_reading:.1f}, closed {t.closed_reading:.1f} -> {out}")
    return out


@hydra.main(config_path="../conf", config_name="calibrate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_calibrate(cfg)


if __name__ == "__main__":
    main()
