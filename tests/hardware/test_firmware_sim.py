"""`make firmware-check` (hardware/check_firmware.py): the trigger sketch built with avr-gcc and the
Arduino AVR core, run in simavr against the modelled IR sensor, passes the check; each broken copy of it
is rejected. Skipped where the toolchain is missing (hardware/install_firmware_deps.sh installs it;
.ci/run runs `make firmware-check` after it). No rig is needed: nothing here is marked `hardware`."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def _load_check():
    spec = importlib.util.spec_from_file_location("check_firmware", REPO / "hardware/check_firmware.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses resolve their module by name
    spec.loader.exec_module(mod)
    return mod


cf = _load_check()


def _tools_missing() -> str | None:
    try:
        cf.tools()
    except cf.ToolMissing as e:
        return str(e)
    return None


_MISSING = _tools_missing()
needs_toolchain = pytest.mark.skipif(
    _MISSING is not None,
    reason=f"firmware toolchain missing ({_MISSING}); .ci/run installs it and runs make firmware-check",
)


# ---------------------------------------------------------------- without the toolchain
def test_every_broken_copy_still_patches_the_sketch_exactly_once():
    src = cf.SKETCH.read_text()
    for br in cf.BROKEN:
        assert cf.broken_sketch(src, br) != src, br.name


def test_a_patch_that_no_longer_applies_is_refused():
    stale = cf.Broken("stale", "a line the sketch no longer has", (("PERIOD_US = 12345;", "x"),))
    with pytest.raises(ValueError, match="occurs 0 times"):
        cf.broken_sketch(cf.SKETCH.read_text(), stale)


def test_the_install_script_installs_the_packages_the_check_names():
    script = (REPO / "hardware/install_firmware_deps.sh").read_text()
    listed = re.search(r"^PACKAGES=\(([^)]*)\)", script, re.M).group(1).split()
    assert tuple(listed) == cf.APT_PACKAGES


def test_the_modelled_pull_spans_the_sensor_and_holds_both_states():
    t = np.arange(0, cf.SIM_SECONDS, 1e-3)
    v = cf.model_volts(t)
    codes = cf.adc_code(v)
    # closer is brighter: the pulled trigger reads higher, inside the 10-bit range
    assert codes.min() == cf.adc_code(cf.sensor_volts(cf.D_OPEN_CM)) > 0
    assert codes.max() == cf.adc_code(cf.sensor_volts(cf.D_CLOSED_CM)) < 2**cf.ADC_BITS - 1
    assert np.isclose(cf.sensor_volts(2.0), 2.6) and np.isclose(cf.sensor_volts(15.0), 0.4)
    names = [h[0] for h in cf.holds()]
    assert names.count("open") >= 2 and "closed" in names
    for state, (a, b) in cf.CALIB_WINDOWS.items():  # the recorded windows lie inside a hold of their state
        assert any(n == state and h0 <= a < b <= h1 for n, h0, h1, _ in cf.holds()), state


# ---------------------------------------------------------------- with it
@pytest.fixture(scope="module")
def built(tmp_path_factory):
    b = cf.board()
    build = tmp_path_factory.mktemp("firmware")
    core, _ = cf.build_core(b, build)
    return b, core, cf.build_harness(build), build


@needs_toolchain
def test_the_sketch_passes_the_check(built):
    b, core, exe, build = built
    fw = cf.check_firmware(cf.SKETCH, b, core, exe, build / "sketch")
    assert fw.build_error is None
    assert fw.res.failures == [], "\n".join(fw.res.report)
    assert 0 < fw.flash <= b.flash_max and 0 < fw.ram <= b.ram_max
    assert fw.capture.lines[0].text == cf.HEADER
    assert len(fw.capture.lines) - 1 == pytest.approx(cf.SIM_SECONDS * cf.RATE_HZ, abs=1)


@needs_toolchain
@pytest.mark.parametrize("broken", cf.BROKEN, ids=[br.name for br in cf.BROKEN])
def test_each_broken_firmware_is_rejected(built, broken):
    b, core, exe, build = built
    d = build / re.sub(r"\W+", "_", broken.name)
    d.mkdir()
    ino = d / cf.SKETCH.name
    ino.write_text(cf.broken_sketch(cf.SKETCH.read_text(), broken))
    fw = cf.check_firmware(ino, b, core, exe, d)
    assert fw.build_error is not None or fw.res.failures, f"{broken.name} passed the check"
    if broken.name == "compiler warning":  # -Werror on the sketch, not just a warning printed
        assert fw.build_error and "-Werror=unused-variable" in fw.build_error
    elif broken.name == "wrong rate":  # the header still says hz=40: only the measured rate catches it
        assert "rate" in fw.res.failures[0] and fw.capture.lines[0].text == cf.HEADER
