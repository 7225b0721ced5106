"""Two-point trigger calibration: record the trigger fully open and fully closed (a serial port
streaming the firmware's lines: a device such as `/dev/ttyACM0` / `COM3` or a pyserial URL such as
`loop://`; or a recorded log with `# mark open` / `# mark closed` sections), take each state's median
reading (a state whose spread exceeds a tenth of the open-closed distance is refused), and write the
rig's calibration file atomically. `run_calibrate(cfg)` is `vil calibrate`'s work: every input is
checked first (`check_inputs`: `rig` a plain file stem, `seconds` in [SECONDS_MIN, SECONDS_MAX],
`baud` one of STANDARD_BAUDS, `source` an existing log, a serial device or a URL, so a mistyped log
name is refused rather than opened as a port), then the file goes to
`<paths.rigs_dir>/calibration/<rig>.yaml` by default, never into the installed `conf/`."""

from __future__ import annotations

import difflib
import glob
import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from vil.core.config import group_options
from vil.hardware.calibration import RigCalibration, TriggerCalibration, load_calibration
from vil.hardware.trigger_log import TriggerLog, parse_lines, read_log

__all__ = [
    "readings_from_log",
    "record_from_serial",
    "calibrate_rig",
    "run_calibrate",
    "check_inputs",
    "CalibrateInputs",
    "STANDARD_BAUDS",
    "RIG_NAME",
]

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


# ------------------------------------------------------------------ the calibration run of `vil calibrate`

SECONDS_MIN, SECONDS_MAX = 0.5, 60.0  # per state: >= 20 samples at the firmware's 40 Hz, and a sane cap
STANDARD_BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 250000, 460800, 500000,
                  921600, 1000000, 2000000)  # fmt: skip
RIG_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]*")  # a file stem: no separators, dots or `..`
_URL = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*://")  # pyserial URL handlers: loop://, socket://, spy://...
_COM = re.compile(r"(\\\\\.\\)?COM\d+", re.IGNORECASE)  # Windows: COM3, \\.\COM12
_SOURCES = "an existing log file, a serial device (/dev/ttyACM0, COM3) or a pyserial URL (loop://)"


@dataclass(frozen=True)
class CalibrateInputs:
    rig: str
    source: str
    is_log: bool  # source is a recorded log file (else a serial port / URL)
    seconds: float
    baud: int
    base: str
    out: Path
    log_out: Path | None


def _get(cfg: DictConfig, key: str) -> Any:
    return "???" if OmegaConf.is_missing(cfg, key) else cfg.get(key)


def _port_errors(src: str) -> list[str] | None:
    """[] for a serial port or URL, [error] for a /dev/ path that does not exist, None for a file path."""
    if _URL.match(src) or _COM.fullmatch(src):
        return []
    if src.startswith("/dev/"):
        if os.path.exists(src):
            return []
        present = sorted(glob.glob("/dev/ttyACM*") + glob.glob("/dev/ttyUSB*") + glob.glob("/dev/cu.*"))
        return [f"source={src!r}: no such serial device; devices present: {present or 'none'}"]
    return None  # not a port: a file path


def _check_source(source: Any, errors: list[str]) -> bool:
    """Is `source` a recorded log file (True) or a serial port / URL (False)? Problems go to `errors`:
    a path that is neither (a mistyped log name, with close matches) is refused, never opened as a port."""
    if source == "???" or source is None or isinstance(source, bool) or not str(source).strip():
        errors.append(f"source={source!r} is required: valid values are {_SOURCES}")
        return False
    src = str(source)
    port = _port_errors(src)
    if port is not None:
        errors.extend(port)
        return False
    p = Path(src)
    if p.is_file():
        return True
    if p.exists():
        errors.append(f"source={src!r} is a directory, not a log file: valid values are {_SOURCES}")
        return False
    near = []
    if p.parent.is_dir():
        names = [c.name for c in p.parent.iterdir() if c.is_file()]
        near = difflib.get_close_matches(p.name, names, n=3, cutoff=0.6)
    hint = f"; close matches in {p.parent}/: {near}" if near else ""
    errors.append(
        f"source={src!r}: no such log file, and not a serial port either; valid values are {_SOURCES}{hint}"
    )
    return False


def check_inputs(cfg: DictConfig) -> CalibrateInputs:
    """The entry point's inputs, checked together before anything is opened or written; raises
    vil.core.validate.ConfigError naming each bad key, its value and the valid values."""
    from vil.core.validate import ConfigError, startup

    startup(cfg, "calibrate")  # unknown keys (a `+second=3` typo), as every entry point does
    errors: list[str] = []

    rig = _get(cfg, "rig")
    if rig == "???" or rig is None or isinstance(rig, bool) or not RIG_NAME.fullmatch(str(rig)):
        errors.append(
            f"rig={rig!r} is not a plain rig name: valid names are file stems of letters, digits, '_' "
            f"and '-' (regex {RIG_NAME.pattern}, e.g. my_rig), since it names <paths.rigs_dir>/calibration/<rig>.yaml"
            + (" (drop the .yaml)" if str(rig).endswith(".yaml") else "")
        )

    seconds = _get(cfg, "seconds")
    ok = isinstance(seconds, (int, float)) and not isinstance(seconds, bool) and math.isfinite(seconds)
    if not ok or not SECONDS_MIN <= seconds <= SECONDS_MAX:
        errors.append(
            f"seconds={seconds!r} is out of range: valid values are a number in [{SECONDS_MIN:g}, "
            f"{SECONDS_MAX:g}] (recording time per trigger state, s)"
        )

    baud = _get(cfg, "baud")
    if isinstance(baud, bool) or baud not in STANDARD_BAUDS:
        errors.append(
            f"baud={baud!r} is not a standard serial rate: valid choices are {list(STANDARD_BAUDS)} "
            "(the firmware's rate, 115200 by default)"
        )

    source = _get(cfg, "source")
    is_log = _check_source(source, errors)

    def path(key: str) -> Path | None:
        v = _get(cfg, key)
        if v is None:
            return None
        p = Path(str(v))
        if p.is_dir():
            errors.append(f"{key}={str(v)!r} is a directory: valid values are a file path (or null)")
        elif p.parent.exists() and not p.parent.is_dir():
            errors.append(f"{key}={str(v)!r}: its parent {str(p.parent)!r} is not a directory")
        return p

    out, log_out = path("out"), path("log_out")
    if log_out is not None and is_log and log_out.resolve() == Path(str(source)).resolve():
        errors.append(f"log_out={str(log_out)!r} is the source log itself: valid values are another path")
    if log_out is not None and out is not None and log_out.resolve() == out.resolve():
        errors.append(f"log_out={str(log_out)!r} and out name the same file: valid values are two paths")

    base = _get(cfg, "base")
    if errors:
        lines = "\n".join(f"  - {e}" for e in errors)
        raise ConfigError(f"invalid configuration for vil.calibrate ({len(errors)} problem(s)):\n{lines}")
    own = Path(str(cfg.paths.rigs_dir)) / "calibration" / f"{rig}.yaml"
    shipped = str(rig) in group_options("calibration")
    return CalibrateInputs(
        rig=str(rig),
        source=str(source),
        is_log=is_log,
        seconds=float(seconds),
        baud=int(baud),
        base=str(base or (own if own.exists() else rig if shipped else "sim")),
        out=out or own,
        log_out=log_out,
    )


def run_calibrate(cfg: DictConfig) -> Path:
    from vil.hardware.calibration import load_calibration

    a = check_inputs(cfg)  # before any port is opened or file written
    base = replace(load_calibration(a.base), name=a.rig)
    if a.is_log:
        log = a.source
    else:
        tmp = None
        if a.log_out is not None:
            a.log_out.parent.mkdir(parents=True, exist_ok=True)
            tmp = a.log_out.with_name(f"{a.log_out.name}.partial-{os.getpid()}")
        try:
            log = record_from_serial(a.source, a.seconds, a.baud, log_path=tmp)
        finally:  # the raw lines are kept even when their parsing fails (or, below, the calibration)
            if tmp is not None and tmp.exists():
                os.replace(tmp, a.log_out)
    rig = calibrate_rig(base, log)
    rig.save(a.out)  # atomic: a temporary file renamed over the old one
    t = rig.trigger
    print(f"rig {rig.name}: open {t.open_reading:.1f}, closed {t.closed_reading:.1f} -> {a.out}")
    if a.out.parent.name == "calibration":  # a config folder: how a run takes it as `calibration=<rig>`
        print(
            f"use it: python -m vil.train hydra.searchpath=[file://{a.out.parent.parent.resolve()}] calibration={rig.name}"
        )
    return a.out
