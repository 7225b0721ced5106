"""`python -m vil.calibrate`: from a recorded log, and from a (pyserial loopback) serial port."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vil.hardware.calibration import load_calibration
from vil.hardware.trigger_calibration import calibrate_rig, record_from_serial
from vil.hardware.trigger_log import parse_lines

REPO = Path(__file__).resolve().parents[2]


def _firmware_lines(rng, state, n=60, t0=0):
    level = {"open": 210.0, "closed": 650.0}[state]
    return [f"{t0 + 25000 * i},{int(round(level + rng.normal(0, 2)))}" for i in range(n)]  # 40 Hz


def test_calibrate_cli_from_a_recorded_log(tmp_path):
    rng = np.random.default_rng(0)
    log = ["# vil-trigger v1 hz=40", "# mark open", *_firmware_lines(rng, "open"),
           "# mark closed", *_firmware_lines(rng, "closed", t0=2_000_000)]  # fmt: skip
    (tmp_path / "calib.log").write_text("\n".join(log))
    out = tmp_path / "my_rig.yaml"
    p = subprocess.run(
        [sys.executable, "-m", "vil.calibrate", "rig=my_rig", f"source={tmp_path / 'calib.log'}",
         "base=d435i_rig", f"out={out}"], cwd=REPO, capture_output=True, text=True)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    rig = load_calibration(out)
    assert (
        rig.name == "my_rig"
        and abs(rig.trigger.open_reading - 210) <= 1
        and abs(rig.trigger.closed_reading - 650) <= 1
    )
    assert rig.camera == load_calibration("d435i_rig").camera  # the other fields come from the base rig
    assert rig.width(210) == pytest.approx(0.085, abs=1e-3) and rig.width(650) == pytest.approx(0, abs=1e-3)


def test_record_from_a_serial_port(tmp_path, monkeypatch):
    """The device streams at 40 Hz through pyserial's loopback port while the user switches states."""
    import threading

    import serial

    port = serial.serial_for_url("loop://", timeout=0.2)
    monkeypatch.setattr(serial, "serial_for_url", lambda url, **kw: port)  # the recorder's own handle
    state, stop = {"level": 210.0}, threading.Event()
    rng = np.random.default_rng(1)

    def firmware():
        i = 0
        while not stop.is_set():
            port.write(f"{25000 * i},{int(round(state['level'] + rng.normal(0, 2)))}\n".encode())
            i += 1
            time.sleep(0.025)

    def user(msg):  # the recorder's prompt: the user moves the trigger, then presses Enter
        state["level"] = 210.0 if "released" in msg else 650.0
        time.sleep(0.1)  # readings of the previous state are in the buffer and must be discarded

    th = threading.Thread(target=firmware, daemon=True)
    th.start()
    try:
        log = record_from_serial("loop://", seconds=0.5, prompt=user, log_path=tmp_path / "rec.log")
    finally:
        stop.set()
        th.join()
    assert len(log.marks["open"]) >= 10 and len(log.marks["closed"]) >= 10 and log.host_t is not None
    assert log.raw[log.marks["closed"]].min() > 600  # nothing of the open state leaked into closed
    rig = calibrate_rig("d435i_rig", log)
    assert abs(rig.trigger.open_reading - 210) <= 2 and abs(rig.trigger.closed_reading - 650) <= 2
    assert (tmp_path / "rec.log").read_text().count("# mark") == 2


def test_bad_calibration_recordings_are_refused():
    rng = np.random.default_rng(2)
    same = parse_lines(
        [
            "# mark open",
            *_firmware_lines(rng, "open"),
            "# mark closed",
            *_firmware_lines(rng, "open", t0=9_000_000),
        ]
    )
    with pytest.raises(ValueError, match="open = closed|spread"):
        calibrate_rig("d435i_rig", same)
    only_open = parse_lines(["# mark open", *_firmware_lines(rng, "open")])
    with pytest.raises(ValueError, match="no samples after '# mark closed'"):
        calibrate_rig("d435i_rig", only_open)
    moving = parse_lines(["# mark open", *[f"{25000 * i},{200 + 5 * i}" for i in range(60)],
                          "# mark closed", *_firmware_lines(rng, "closed", t0=9_000_000)])  # fmt: skip
    with pytest.raises(ValueError, match="spread .* the trigger moved"):
        calibrate_rig("d435i_rig", moving)
