"""The trigger firmware's serial line format and its parser (hardware/README.md, Firmware).
Each line the microcontroller prints is one sample, `<device_time_us>,<raw>` (integer microseconds since
boot, ADC counts; e.g. `1234567,412`); lines starting with `#` are comments, among them `# mark open` /
`# mark closed`, which the recorder (`python -m vil.calibrate`) writes while the user holds the trigger
in that state. A log saved by the host prefixes each line with its receive time in seconds,
`<host_time_s>,<device_time_us>,<raw>`. The parser refuses missing columns and device time going
backwards. The format: docs/hardware.md."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["TriggerLog", "parse_lines", "read_log"]


@dataclass
class TriggerLog:
    device_t: np.ndarray  # (N,) device clock, seconds
    raw: np.ndarray  # (N,) raw readings
    host_t: np.ndarray | None = None  # (N,) host receive time, seconds (saved logs only)
    marks: dict[str, list[int]] = field(default_factory=dict)  # mark -> sample indices after it

    def __len__(self) -> int:
        return len(self.raw)

    def rate_hz(self) -> float:
        return float((len(self) - 1) / (self.device_t[-1] - self.device_t[0])) if len(self) > 1 else 0.0


def parse_lines(lines: Iterable[str], source: str = "<lines>") -> TriggerLog:
    dev, raw, host = [], [], []
    marks: dict[str, list[int]] = {}
    current: str | None = None
    ncols = None
    for i, line in enumerate(lines, 1):
        line = line.strip()
        if not line:
            continue
        if line.startswith("#"):
            words = line[1:].split()
            if len(words) == 2 and words[0] == "mark":
                current = words[1]
                marks.setdefault(current, [])
            continue
        parts = line.split(",")
        if ncols is None:
            ncols = len(parts)
            if ncols not in (2, 3):
                raise ValueError(
                    f"{source}:{i}: {ncols} columns in {line!r}; expected 'device_us,raw' or "
                    "'host_s,device_us,raw'"
                )
        if len(parts) != ncols:
            raise ValueError(f"{source}:{i}: {len(parts)} columns in {line!r}, earlier lines had {ncols}")
        try:
            vals = [float(p) for p in parts]
        except ValueError as e:
            raise ValueError(f"{source}:{i}: not a number in {line!r}") from e
        if ncols == 3:
            host.append(vals[0])
        dev.append(vals[-2] * 1e-6)
        raw.append(vals[-1])
        if current is not None:
            marks[current].append(len(raw) - 1)
        if len(dev) > 1 and dev[-1] <= dev[-2]:
            raise ValueError(
                f"{source}:{i}: device time goes backwards or repeats ({dev[-2]:.6f} s then {dev[-1]:.6f} s); "
                "the log is corrupt or two sessions were concatenated"
            )
    if not raw:
        raise ValueError(f"{source}: no samples")
    return TriggerLog(np.array(dev), np.array(raw), np.array(host) if host else None, marks)


def read_log(path: str | Path) -> TriggerLog:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"trigger log {p} does not exist")
    with p.open() as f:
        return parse_lines(f, str(p))
