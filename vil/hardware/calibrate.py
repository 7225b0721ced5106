"""Two-point trigger calibration: record the trigger fully open and fully closed, write the rig file.

Sources: a serial port (pyserial URL or device: `/dev/ttyACM0`, `COM3`, `loop://`) streaming the
firmware's lines, or a recorded log with `# mark open` / `# mark closed` sections. The reading of a
state is the median of its samples; a state whose spread is larger than a tenth of the open-closed
distance is refused (the trigger moved, or the sensor is noisy/unplugged).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from vil.hardware.calibration import RigCalibration, TriggerCalibration, load_calibration
from vil.hardware.trigger_log import TriggerLog, parse_lines, read_log

__all__ = ["readings_from_log", "record_from_serial", "calibrate_rig"]

STATES = ("open", "closed")


def readings_from_log(log: TriggerLog) -> dict[str, np.ndarray]:
    missing = [s for s in STATES if not log.marks.get(s)]
    if missing:
        raise ValueError(
            f"calibration log has no samples after '# mark {missing[0]}' (marks found: {sorted(log.marks)}); "
            "record both states"
        )
    return {s: log.raw[log.marks[s]] for s in STATES}


def record_from_serial(
    port: str,
    seconds: float = 2.0,
    baud: int = 115200,
    prompt: Callable[[str], object] = input,
    log_path: Path | None = None,
) -> TriggerLog:
    """Record each state for `seconds` after the user confirms it; the lines are kept as a log."""
    import serial

    lines: list[str] = []
    with serial.serial_for_url(port, baudrate=baud, timeout=0.2) as ser:
        for state in STATES:
            prompt(
                f"Hold the trigger fully {'released (jaws open)' if state == 'open' else 'pulled (jaws closed)'}, then press Enter"
            )
            ser.reset_input_buffer()
            ser.readline()  # the flush may have cut a line in two: drop the rest of it
            lines.append(f"# mark {state}")
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                raw = ser.readline().decode("ascii", errors="replace").strip()
                if raw and not raw.startswith("#"):
                    lines.append(f"{time.time():.6f},{raw}")
    if log_path is not None:
        Path(log_path).write_text("\n".join(lines) + "\n")
    return parse_lines(lines, port)


def calibrate_rig(base: RigCalibration | str, log: TriggerLog | str | Path) -> RigCalibration:
    rig = base if isinstance(base, RigCalibration) else load_calibration(base)
    log = log if isinstance(log, TriggerLog) else read_log(log)
    r = readings_from_log(log)
    o, c = float(np.median(r["open"])), float(np.median(r["closed"]))
    trig = TriggerCalibration(o, c)  # refuses open = closed
    for s in STATES:
        spread = float(np.percentile(r[s], 95) - np.percentile(r[s], 5))
        if spread > 0.1 * abs(o - c):
            raise ValueError(
                f"trigger state {s!r} spread {spread:.1f} counts is over 10 % of the open-closed distance "
                f"{abs(o - c):.1f}: the trigger moved while recording or the sensor is noisy"
            )
    return replace(rig, trigger=trig)
