"""`python -m vil.calibrate` refuses bad inputs before it opens a port or writes a file: each error
names the key, the bad value and the valid range or choices, and nothing under conf/ changes."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import compose_config
from vil.core.config import CONF_DIR
from vil.core.validate import ConfigError
from vil.hardware.calibration import load_calibration
from vil.hardware.trigger_calibration import STANDARD_BAUDS, check_inputs, run_calibrate

REPO = Path(__file__).resolve().parents[2]


def _conf_digest() -> dict[str, str]:
    """Every file under conf/ (the calibration group and anything a `rig=../x` could reach)."""
    return {
        str(p.relative_to(CONF_DIR)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(CONF_DIR.rglob("*"))
        if p.is_file()
    }


def _cfg(*overrides: str):
    return compose_config("calibrate", overrides)


def _log(path: Path) -> Path:
    rng = np.random.default_rng(0)
    lines = ["# mark open"] + [f"{25000 * i},{int(210 + rng.normal(0, 2))}" for i in range(40)]
    lines += ["# mark closed"] + [f"{2_000_000 + 25000 * i},{int(650 + rng.normal(0, 2))}" for i in range(40)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def no_serial(monkeypatch):
    """Fails the test if anything tries to open a serial port."""
    import serial

    def refuse(url, **kw):
        raise AssertionError(f"a serial port was opened: {url!r}")

    monkeypatch.setattr(serial, "serial_for_url", refuse)


@pytest.mark.parametrize(
    "override, needles",
    [
        ("seconds=0.1", ["seconds=0.1", "[0.5, 60]"]),
        ("seconds=-2", ["seconds=-2", "[0.5, 60]"]),
        ("seconds=1e9", ["seconds=1000000000.0", "[0.5, 60]"]),
        ("seconds=abc", ["seconds='abc'", "[0.5, 60]"]),
        ("baud=12345", ["baud=12345", "not a standard serial rate", str(list(STANDARD_BAUDS))]),
        ("baud=0", ["baud=0", "115200"]),
        ("rig=../x", ["rig='../x'", "file stems", "[A-Za-z0-9_][A-Za-z0-9_-]*"]),
        ("rig=sub/my_rig", ["rig='sub/my_rig'", "file stems"]),
        ("rig=my_rig.yaml", ["rig='my_rig.yaml'", "drop the .yaml"]),
        ("source=/dev/ttyNOSUCH9", ["source='/dev/ttyNOSUCH9'", "no such serial device"]),
    ],
)
def test_bad_values_are_refused_with_the_valid_range(tmp_path, no_serial, override, needles):
    src = _log(tmp_path / "calib.log")
    base = [f"source={src}", "rig=my_rig", f"out={tmp_path / 'out.yaml'}"]
    cfg = _cfg(*[o for o in base if o.split("=")[0] != override.split("=")[0]], override)
    before = _conf_digest()
    with pytest.raises(ConfigError) as e:
        run_calibrate(cfg)
    msg = str(e.value)
    assert "1 problem(s)" in msg and all(n in msg for n in needles), msg
    assert _conf_digest() == before and not (tmp_path / "out.yaml").exists()


def test_a_mistyped_log_path_is_not_opened_as_a_serial_port(tmp_path, no_serial):
    _log(tmp_path / "calib.log")
    before = _conf_digest()
    with pytest.raises(ConfigError) as e:
        run_calibrate(_cfg("rig=my_rig", f"source={tmp_path / 'calib.lg'}"))
    msg = str(e.value)
    assert f"source='{tmp_path / 'calib.lg'}': no such log file, and not a serial port" in msg, msg
    assert "an existing log file, a serial device (/dev/ttyACM0, COM3) or a pyserial URL" in msg
    assert "close matches" in msg and "calib.log" in msg  # the file the user meant
    assert _conf_digest() == before and not (CONF_DIR / "calibration" / "my_rig.yaml").exists()


def test_a_directory_is_not_a_log(tmp_path, no_serial):
    with pytest.raises(ConfigError, match=r"is a directory, not a log file"):
        check_inputs(_cfg("rig=my_rig", f"source={tmp_path}"))


def test_every_problem_is_reported_at_once(tmp_path, no_serial):
    before = _conf_digest()
    with pytest.raises(ConfigError) as e:
        run_calibrate(_cfg("rig=../../etc/x", "source=nope.log", "seconds=0", "baud=1234"))
    msg = str(e.value)
    assert "4 problem(s)" in msg and all(k in msg for k in ("rig=", "source=", "seconds=0", "baud=1234")), msg
    assert _conf_digest() == before


def test_ports_and_urls_pass_the_source_check(tmp_path):
    for src in ("loop://", "socket://localhost:7777", "COM3", "/dev/null"):
        a = check_inputs(_cfg("rig=my_rig", f"source={src}"))
        assert not a.is_log and a.baud == 115200 and a.seconds == 2.0
        assert (
            a.out == Path("rigs/calibration/my_rig.yaml") and a.base == "sim"
        )  # the user's folder, not conf/
    a = check_inputs(_cfg("rig=d435i_rig", f"source={_log(tmp_path / 'c.log')}", "baud=9600", "seconds=1"))
    assert a.is_log and a.baud == 9600 and a.base == "d435i_rig"  # a shipped rig of that name is the base


def test_a_refused_calibration_keeps_the_old_rig_file_and_the_raw_log(tmp_path, monkeypatch):
    """The trigger moved while recording: the existing rig file is untouched and the raw lines stay."""
    import vil.hardware.trigger_calibration as hc

    def record(port, seconds, baud, log_path=None, **kw):
        lines = ["# mark open", *[f"1.0,{25000 * i},{200 + 40 * (i % 5)}" for i in range(30)]]
        lines += ["# mark closed", *[f"2.0,{900000 + 25000 * i},650" for i in range(30)]]
        Path(log_path).write_text("\n".join(lines) + "\n")
        return hc.parse_lines(lines, port)

    monkeypatch.setattr(hc, "record_from_serial", record)
    out = tmp_path / "rig.yaml"
    load_calibration("d435i_rig").save(out)
    old = out.read_bytes()
    with pytest.raises(ValueError, match="spread"):
        run_calibrate(_cfg("rig=my_rig", "source=loop://", f"out={out}", f"log_out={tmp_path / 'raw.log'}"))
    assert out.read_bytes() == old and (tmp_path / "raw.log").read_text().startswith("# mark open")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw.log", "rig.yaml"]  # no partial files


def test_the_cli_refuses_a_path_escaping_rig_name(tmp_path):
    before = _conf_digest()
    p = subprocess.run(
        [sys.executable, "-m", "vil.calibrate", "rig=../escaped", f"source={_log(tmp_path / 'c.log')}"],
        cwd=REPO, capture_output=True, text=True,
    )  # fmt: skip
    assert p.returncode != 0 and "rig='../escaped' is not a plain rig name" in p.stderr, p.stderr[-2000:]
    assert _conf_digest() == before and not (CONF_DIR / "escaped.yaml").exists()
