"""`make firmware-check`: the trigger firmware built for an Arduino Nano and run in simavr, end to end.

    .venv/bin/python hardware/check_firmware.py [--build-dir outputs/firmware_check] [--no-self-test]

1. Build. `hardware/firmware/trigger_stream/trigger_stream.ino` is compiled as the Arduino IDE does it
   (the .ino behind `#include <Arduino.h>`, the flags of the core's platform.txt) with Debian's avr-gcc
   against Debian's Arduino AVR core for the ATmega328P (board `nano`, boards.txt): the sketch with
   -Wall -Wextra -Werror, the core with its own default warnings (they are not the sketch's to fix).
   Flash and RAM use (avr-size) are printed against the Nano's limits.
2. Run. `hardware/sim/trigger_harness.c` (libsimavr) runs the ELF on simavr's ATmega328P at 16 MHz
   with AVcc = 5 V for SIM_SECONDS simulated seconds. ADC0 is driven by a model of the IR sensor's
   voltage (written here, independent of vil's calibration code) during a scripted trigger pull, open ->
   half -> closed -> open; every byte the firmware writes to UART0 is captured with its simulated time.
3. Check. The capture is parsed by vil.hardware.trigger_log; a log of 1 s held open and 1 s held closed
   (as `python -m vil.calibrate` records one) is calibrated by vil.calibrate's two-point calibration
   (vil.hardware.trigger_calibration.calibrate_rig; for the real firmware the `python -m vil.calibrate` entry point
   too, which must write the same readings), and:
     - the first line is exactly HEADER, and every other line is `<device_us>,<raw>` (integers);
     - the rate is 40 Hz +- RATE_TOL in simulated time (the mean, and every interval), and the device's
       own clock (micros()) says the same;
     - every raw value is the firmware's 4x mean of a 10-bit ADC reading the modelled voltage: within
       RAW_TOL counts of the ATmega328P datasheet's conversion of the model at the conversion instants
       (simavr's ADC scales by 1023 / Vref where the datasheet has 1024: up to 1 count lower, near 5 V);
     - the calibration's widths are within HOLD_TOL_MM of the scripted widths wherever the trigger is
       held open or closed, and within LINE_TOL_MM of the two-point line through the model's own open
       and closed voltages at every sample (the two-point map is linear in the reading, the sensor is
       not linear in distance: mid-stroke the map and the scripted width differ by the model's
       nonlinearity, which is printed).
4. Self-test. Broken copies of the sketch (patched here, at build time: the sketch is never edited) go
   through the same build, run and checks; each must be rejected. A broken build that passes fails the
   check, as does a patch that no longer applies to the sketch.
Exit status: 0 passed, 1 a check failed (or a broken build was not caught), 2 a tool is missing
(hardware/install_firmware_deps.sh installs them on Debian 12).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # vil from this checkout (hardware/ is not a package)
    sys.path.insert(0, str(ROOT))

SKETCH = ROOT / "hardware/firmware/trigger_stream/trigger_stream.ino"
HARNESS_SRC = ROOT / "hardware/sim/trigger_harness.c"
DEFAULT_BUILD = ROOT / "outputs/firmware_check"

# ------------------------------------------------------------------------------------------ the build
AVR_CORE = Path("/usr/share/arduino/hardware/arduino/avr")  # Debian 12: arduino-core-avr 1.8.7
SIMAVR_INCLUDE = Path("/usr/include/simavr")  # Debian 12: libsimavr-dev 1.6
BOARD = "nano"  # boards.txt: Arduino Nano ...
CPU = "atmega328"  # ... with its ATmega328P (the current bootloader)
ARDUINO_VERSION = "10807"  # -DARDUINO: the IDE version that ships core 1.8.7
APT_PACKAGES = (
    "gcc-avr",
    "binutils-avr",
    "avr-libc",
    "arduino-core-avr",
    "libsimavr-dev",
    "gcc",
    "libc6-dev",
)
# platform.txt of the core (compiler.*.flags, recipe.*.pattern), minus -MMD (no dependency files here)
CFLAGS = [
    "-c",
    "-g",
    "-Os",
    "-std=gnu11",
    "-ffunction-sections",
    "-fdata-sections",
    "-flto",
    "-fno-fat-lto-objects",
]
CXXFLAGS = ["-c", "-g", "-Os", "-std=gnu++11", "-fpermissive", "-fno-exceptions", "-ffunction-sections",
            "-fdata-sections", "-fno-threadsafe-statics", "-Wno-error=narrowing", "-flto"]  # fmt: skip
SFLAGS = ["-c", "-g", "-x", "assembler-with-cpp", "-flto"]
LDFLAGS = ["-Os", "-g", "-flto", "-fuse-linker-plugin", "-Wl,--gc-sections"]
SKETCH_WARNINGS = ["-Wall", "-Wextra", "-Werror"]  # the IDE's "All" warnings, as errors
# Core 1.8.7 is written for avr-gcc 7.3; Debian's avr-gcc 5.4 <float.h> defines DECIMAL_DIG for C99
# only, and WString.cpp uses it from C++. Defined as GCC >= 6 defines it in C++11 (the same value).
CORE_COMPAT = ["-DDECIMAL_DIG=__DECIMAL_DIG__"]

# ------------------------------------------------------------------------------------ the simulation
SIM_SECONDS = 6.0
TRACE_STEP_S = 1e-4  # the voltage trace handed to the harness (linear in between: < 0.01 mV off here)
VREF = 5.0  # AVcc of the Nano, the ADC's reference (analogReference(DEFAULT))
STROKE_MM = 85.0  # the handheld's jaws, the Robotiq 2F-85's stroke (conf/calibration/d435i_rig.yaml)
BASE_RIG = "d435i_rig"  # the rig whose other fields the check's calibration copies (its stroke: 85 mm)
CALIB_RIG = "firmware_check"  # the calibrated rig's name

# The IR sensor: a Sharp GP2Y0A51SK0F-like inverse law, V = a / (d + d0), through 2.6 V at 2 cm and
# 0.4 V at 15 cm (the ends of its range; hardware/README.md: "Vo reaches ~2.6 V at 2 cm").
_V_NEAR, _D_NEAR, _V_FAR, _D_FAR = 2.6, 2.0, 0.4, 15.0
SENSOR_D0_CM = (_V_FAR * _D_FAR - _V_NEAR * _D_NEAR) / (_V_NEAR - _V_FAR)
SENSOR_A_VCM = _V_NEAR * (_D_NEAR + SENSOR_D0_CM)
# The trigger: its back plate 6 cm from the sensor when released (jaws open), 2 cm pulled fully (jaws
# closed); the linkage moves the jaws linearly with the plate.
D_OPEN_CM, D_CLOSED_CM = 6.0, 2.0
# The scripted pull: jaw width (mm) at key times (s), eased (cosine) in between; equal neighbours = a hold.
PULL = ((0.0, 85.0), (1.5, 85.0), (2.0, 42.5), (2.5, 42.5), (3.0, 0.0), (4.5, 0.0), (5.25, 85.0), (6.0, 85.0))
# What the user holds while `vil.calibrate` records (1 s each, inside the holds above)
CALIB_WINDOWS = {"open": (0.25, 1.25), "closed": (3.25, 4.25)}

# --------------------------------------------------------------------------------------- the checks
HEADER = "# vil-trigger v1 hz=40 adc_bits=10"
RATE_HZ, RATE_TOL = 40.0, 0.01  # 40 Hz +- 1 %, the mean rate and every sample interval
DEVICE_CLOCK_SPREAD_US = 100.0  # micros() at a sample vs the simulated time of its first conversion
OVERSAMPLE = 4  # conversions per sample (the sketch's header comment and hardware/README.md)
ADC_BITS = 10
RAW_TOL = 1  # counts, vs the datasheet's conversion of the model (simavr's: up to 1 lower, see above)
HARNESS_MV_TOL = 1.0  # the harness's ADC input against the model (rounding to simavr's millivolts)
HOLD_TOL_MM = 0.5  # calibration width vs scripted width where the trigger is held open or closed (~2 counts)
LINE_TOL_MM = 1.0  # calibration width vs the model's two-point line at every sample (~4 counts)


class ToolMissing(RuntimeError):
    pass


class BuildFailed(RuntimeError):
    pass


# =============================================================================================== model
def sensor_volts(d_cm):
    """The sensor's output (V) at a distance (cm) of the trigger's back plate."""
    return SENSOR_A_VCM / (np.asarray(d_cm, float) + SENSOR_D0_CM)


def scripted_width_mm(t):
    """The scripted jaw width (mm) at simulated time t (s)."""
    t = np.asarray(t, float)
    ts = np.array([k[0] for k in PULL])
    ws = np.array([k[1] for k in PULL])
    i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
    u = np.clip((t - ts[i]) / (ts[i + 1] - ts[i]), 0.0, 1.0)
    ease = 0.5 - 0.5 * np.cos(np.pi * u)
    return ws[i] + (ws[i + 1] - ws[i]) * ease


def plate_distance_cm(width_mm):
    return D_CLOSED_CM + (D_OPEN_CM - D_CLOSED_CM) * np.asarray(width_mm, float) / STROKE_MM


def model_volts(t):
    """The modelled ADC0 voltage at simulated time t (s)."""
    return sensor_volts(plate_distance_cm(scripted_width_mm(t)))


def adc_code(volts):
    """The ATmega328P's single-ended conversion (datasheet: ADC = Vin * 1024 / Vref, truncated)."""
    return np.clip(np.floor(np.asarray(volts, float) * 1024.0 / VREF), 0, 2**ADC_BITS - 1).astype(int)


def holds() -> list[tuple[str, float, float, float]]:
    """(name, start, end, width) of each stretch where the script holds the trigger still."""
    names = {STROKE_MM: "open", 0.0: "closed", STROKE_MM / 2: "half"}
    out = []
    for (t0, w0), (t1, w1) in itertools.pairwise(PULL):
        if w0 == w1:
            out.append((names.get(w0, f"{w0:g} mm"), t0, t1, w0))
    return out


# =============================================================================================== build
def _run(cmd: list[str], what: str, cwd: Path | None = None) -> str:
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if r.returncode:
        msg = (r.stderr or r.stdout).strip()
        raise BuildFailed(f"{what} failed ({Path(cmd[0]).name} exit {r.returncode}):\n{msg}")
    return r.stdout + r.stderr


def tools() -> dict[str, str]:
    """The toolchain's paths and versions; raises ToolMissing naming what is absent and how to get it."""
    need = {t: shutil.which(t) for t in ("avr-gcc", "avr-g++", "avr-gcc-ar", "avr-size", "gcc")}
    missing = [t for t, p in need.items() if p is None]
    if not (AVR_CORE / "cores/arduino/Arduino.h").is_file():
        missing.append(f"the Arduino AVR core ({AVR_CORE})")
    if not (SIMAVR_INCLUDE / "sim_avr.h").is_file():
        missing.append(f"libsimavr's headers ({SIMAVR_INCLUDE})")
    if missing:
        raise ToolMissing(
            f"missing: {', '.join(missing)}. On Debian 12: hardware/install_firmware_deps.sh "
            f"(apt-get install {' '.join(APT_PACKAGES)})"
        )
    out = {k: v for k, v in need.items() if v}
    out["avr-gcc version"] = _run(["avr-gcc", "-dumpversion"], "avr-gcc -dumpversion").strip()
    out["core version"] = _platform_version()
    out["simavr version"] = _deb_version("libsimavr-dev")
    return out


def _platform_version() -> str:
    m = re.search(r"^version=(\S+)", (AVR_CORE / "platform.txt").read_text(), re.M)
    return m.group(1) if m else "unknown"


def _deb_version(pkg: str) -> str:
    try:
        r = subprocess.run(["dpkg-query", "-W", "-f=${Version}", pkg], capture_output=True, text=True)
        return r.stdout.strip() or "unknown"
    except FileNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class Board:
    mcu: str
    f_cpu: int
    variant: str
    define: str
    flash_max: int
    ram_max: int


def board() -> Board:
    """The Nano's build properties, from the core's boards.txt."""
    props = {}
    for line in (AVR_CORE / "boards.txt").read_text().splitlines():
        k, sep, v = line.partition("=")
        if sep and not line.lstrip().startswith("#"):
            props[k.strip()] = v.strip()

    def get(key: str) -> str:
        for k in (f"{BOARD}.menu.cpu.{CPU}.{key}", f"{BOARD}.{key}"):
            if k in props:
                return props[k]
        raise BuildFailed(f"{AVR_CORE / 'boards.txt'} has no {BOARD}.{key}")

    return Board(
        mcu=get("build.mcu"),
        f_cpu=int(get("build.f_cpu").rstrip("L")),
        variant=get("build.variant"),
        define=f"ARDUINO_{get('build.board')}",
        flash_max=int(get("upload.maximum_size")),
        ram_max=int(get("upload.maximum_data_size")),
    )


def _defines(b: Board) -> list[str]:
    return [f"-mmcu={b.mcu}", f"-DF_CPU={b.f_cpu}L", f"-DARDUINO={ARDUINO_VERSION}", f"-D{b.define}",
            "-DARDUINO_ARCH_AVR"]  # fmt: skip


def _includes(b: Board) -> list[str]:
    return [f"-I{AVR_CORE / 'cores/arduino'}", f"-I{AVR_CORE / 'variants' / b.variant}"]


def build_core(b: Board, build_dir: Path) -> tuple[Path, str]:
    """The Arduino core as an archive (core.a), built once per set of flags and core files."""
    src = sorted(p for p in (AVR_CORE / "cores/arduino").iterdir() if p.suffix in (".c", ".cpp", ".S"))
    key = hashlib.sha256(
        repr(
            (
                _defines(b),
                _includes(b),
                CFLAGS,
                CXXFLAGS,
                SFLAGS,
                CORE_COMPAT,
                _platform_version(),
                _run(["avr-gcc", "--version"], "avr-gcc --version"),
                [(p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in src],
            )
        ).encode()  # fmt: skip
    ).hexdigest()[:12]
    out = build_dir / f"core-{key}"
    archive = out / "core.a"
    if archive.is_file():
        return archive, f"{len(src)} files, cached ({archive.relative_to(build_dir)})"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    objs = []
    for p in src:
        o = out / f"{p.name}.o"
        if p.suffix == ".c":
            cmd = ["avr-gcc", *CFLAGS]
        elif p.suffix == ".cpp":
            cmd = ["avr-g++", *CXXFLAGS, *CORE_COMPAT]
        else:
            cmd = ["avr-gcc", *SFLAGS]
        _run([*cmd, *_defines(b), *_includes(b), str(p), "-o", str(o)], f"compiling the core's {p.name}")
        objs.append(str(o))
    tmp = out / "core.a.partial"
    _run(["avr-gcc-ar", "rcs", str(tmp), *objs], "archiving the core")
    tmp.rename(archive)
    return (
        archive,
        f"{len(src)} files compiled with the core's default warnings ({archive.relative_to(build_dir)})",
    )


def build_sketch(ino: Path, b: Board, core: Path, out: Path) -> Path:
    """The sketch's ELF: the .ino as the IDE preprocesses it (behind `#include <Arduino.h>`, with a
    #line so diagnostics name the .ino), compiled with SKETCH_WARNINGS, linked with the core."""
    out.mkdir(parents=True, exist_ok=True)
    cpp = out / f"{ino.name}.cpp"
    cpp.write_text(f'#include <Arduino.h>\n#line 1 "{_rel(ino)}"\n{ino.read_text()}')
    obj, elf = out / f"{ino.name}.cpp.o", out / f"{ino.stem}.elf"
    _run(["avr-g++", *CXXFLAGS, *SKETCH_WARNINGS, *_defines(b), *_includes(b), str(cpp), "-o", str(obj)],
         f"compiling {_rel(ino)} ({' '.join(SKETCH_WARNINGS)})")  # fmt: skip
    _run(["avr-gcc", *LDFLAGS, f"-mmcu={b.mcu}", "-o", str(elf), str(obj), str(core), "-lm"], "linking")
    return elf


def memory_use(elf: Path) -> tuple[int, int]:
    """(flash, static RAM) bytes as the IDE counts them: .text + .data, and .data + .bss + .noinit."""
    sizes = {}
    for line in _run(["avr-size", "-A", str(elf)], "avr-size").splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    flash = sizes.get(".text", 0) + sizes.get(".data", 0)
    return flash, sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes.get(".noinit", 0)


def build_harness(build_dir: Path) -> Path:
    exe = build_dir / "trigger_harness"
    if exe.is_file() and exe.stat().st_mtime_ns > HARNESS_SRC.stat().st_mtime_ns:
        return exe
    build_dir.mkdir(parents=True, exist_ok=True)
    _run(["gcc", "-O2", "-std=gnu11", "-Wall", "-Wextra", "-Werror", f"-I{SIMAVR_INCLUDE}", str(HARNESS_SRC),
          "-o", str(exe), "-lsimavr", "-lm"], f"compiling {_rel(HARNESS_SRC)}")  # fmt: skip
    return exe


def _rel(p: Path) -> str:
    try:
        return str(p.resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


# ================================================================================================ run
@dataclass
class Line:
    text: str  # without the line ending
    ending: bytes
    t_first_byte: float  # simulated seconds
    t_end: float  # the '\n' byte's time: when the host has the line
    convs: list[tuple[float, int, int]]  # (t, channel, mV) of the conversions started since the last line


@dataclass
class Capture:
    lines: list[Line]
    raw: bytes
    n_conversions: int
    end: str
    sim_s: float
    wall_s: float


def simulate(exe: Path, elf: Path, out: Path, seconds: float, f_cpu: int) -> Capture:
    out.mkdir(parents=True, exist_ok=True)
    trace, events = out / "adc0_trace.txt", out / "events.txt"
    n = int(round(seconds / TRACE_STEP_S)) + 1
    v = model_volts(np.arange(n) * TRACE_STEP_S)
    trace.write_text(f"{TRACE_STEP_S:.9g} {n}\n" + "\n".join(f"{x:.6f}" for x in v) + "\n")
    t0 = time.perf_counter()
    r = subprocess.run([str(exe), str(elf), str(trace), f"{seconds:g}", str(events)],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    wall = time.perf_counter() - t0
    if r.returncode not in (0, 2):
        raise BuildFailed(f"the harness failed (exit {r.returncode}): {(r.stderr or r.stdout).strip()}")
    lines, raw, pending, cur, end, n_conv, sim_end = [], bytearray(), [], None, "none", 0, 0.0
    for ev in events.read_text().splitlines():
        kind, cycle, *rest = ev.split()
        t = int(cycle) / f_cpu
        if kind == "A":
            pending.append((t, int(rest[0]), int(rest[1])))
            n_conv += 1
        elif kind == "U":
            byte = int(rest[0])
            raw.append(byte)
            if cur is None:
                cur = {"t": t, "convs": pending, "bytes": bytearray()}
                pending = []
            cur["bytes"].append(byte)
            if byte == 0x0A:
                body = bytes(cur["bytes"])
                text = body.rstrip(b"\r\n")
                lines.append(Line(text.decode("latin-1"), body[len(text) :], cur["t"], t, cur["convs"]))
                cur = None
        elif kind == "E":
            end, sim_end = rest[0], t
    (out / "capture.txt").write_bytes(bytes(raw))
    return Capture(lines, bytes(raw), n_conv, end, sim_end, wall)


# ============================================================================================= checks
@dataclass
class Result:
    failures: list[str] = field(default_factory=list)
    report: list[str] = field(default_factory=list)

    def fail(self, msg: str) -> None:
        self.failures.append(msg)

    def say(self, msg: str) -> None:
        self.report.append(msg)


def _ok(good: bool) -> str:
    return "ok" if good else "FAIL"


def check_capture(cap: Capture, work: Path) -> Result:
    """Every check of the module docstring on one capture; stops early only where the later checks
    would have nothing to read."""
    from vil.hardware.trigger_calibration import calibrate_rig
    from vil.hardware.calibration import load_calibration
    from vil.hardware.trigger_log import parse_lines

    res = Result()
    if cap.end != "time":
        res.fail(f"the firmware stopped after {cap.sim_s:.3f} s simulated (simavr: {cap.end})")
    if not cap.lines:
        res.fail("no line on UART0")
        return res
    bad = sorted({b for b in cap.raw if b > 0x7E or (b < 0x20 and b not in (0x0A, 0x0D))})
    if bad:
        res.fail(f"UART0 carried non-text bytes {[hex(b) for b in bad[:8]]}")

    header, data = cap.lines[0], cap.lines[1:]
    res.say(f"header: {header.text!r}  [{_ok(header.text == HEADER)}]")
    if header.text != HEADER:
        res.fail(f"the first line is {header.text!r}, not the header {HEADER!r}")
    fmt = re.compile(r"\d+,\d+")
    for i, ln in enumerate(data, 2):
        if not fmt.fullmatch(ln.text) or ln.ending != b"\r\n":
            res.fail(f"line {i} is {ln.text!r} + {ln.ending!r}, not '<device_us>,<raw>' + CRLF (println)")
            break
    res.say("first lines: " + "  ".join(repr(ln.text) for ln in data[:5]))
    try:
        log = parse_lines([ln.text for ln in cap.lines], "UART0")
    except ValueError as e:
        res.fail(f"vil.hardware.trigger_log refused the capture: {e}")
        return res
    if len(log) != len(data):
        res.fail(f"trigger_log read {len(log)} samples from {len(data)} data lines")
        return res

    # -- the conversions behind each sample
    counts = {len(ln.convs) for ln in data}
    channels = {c[1] for ln in data for c in ln.convs}
    if counts != {OVERSAMPLE} or channels != {0}:
        res.fail(
            f"samples are made of {sorted(counts)} conversion(s) on channel(s) {sorted(channels)}, "
            f"not {OVERSAMPLE} of ADC0 (A0)"
        )
    if any(not ln.convs for ln in data):
        return res

    # -- rate, in simulated time (when each sample's first conversion started) and on the device's clock
    t_sample = np.array([ln.convs[0][0] for ln in data])
    dt = np.diff(t_sample)
    rate = (len(t_sample) - 1) / (t_sample[-1] - t_sample[0]) if len(t_sample) > 1 else 0.0
    lo, hi = RATE_HZ * (1 - RATE_TOL), RATE_HZ * (1 + RATE_TOL)
    good = lo <= rate <= hi and bool(dt.size) and bool(np.all(np.abs(dt * RATE_HZ - 1) <= RATE_TOL))
    res.say(
        f"rate: {rate:.3f} Hz in simulated time over {len(dt)} intervals ({dt.min() * 1e3:.3f}-"
        f"{dt.max() * 1e3:.3f} ms; header hz=40, allowed {lo:g}-{hi:g} Hz for the mean and every interval)  "
        f"[{_ok(good)}]"
    )
    if not lo <= rate <= hi:
        res.fail(f"rate {rate:.3f} Hz in simulated time is outside {RATE_HZ:g} Hz +- {RATE_TOL:.0%}")
    elif not good:
        k = int(np.argmax(np.abs(dt * RATE_HZ - 1)))
        res.fail(
            f"sample interval {k} is {dt[k] * 1e3:.3f} ms, outside {1e3 / RATE_HZ:g} ms +- {RATE_TOL:.0%}"
        )
    offset_us = (t_sample - log.device_t) * 1e6
    spread = float(offset_us.max() - offset_us.min())
    dev_rate = log.rate_hz()
    good = spread <= DEVICE_CLOCK_SPREAD_US and lo <= dev_rate <= hi
    res.say(
        f"device clock: {dev_rate:.3f} Hz from device_us; simulated time of a sample's first conversion "
        f"- its device_us = {np.median(offset_us):.0f} us (spread {spread:.0f} us, allowed "
        f"{DEVICE_CLOCK_SPREAD_US:g})  [{_ok(good)}]"
    )
    if not good:
        res.fail(
            f"device_us does not follow simulated time: {dev_rate:.3f} Hz on the device clock, the stamp to "
            f"sampling delay varies by {spread:.0f} us (allowed {DEVICE_CLOCK_SPREAD_US:g} us)"
        )

    # -- raw values: the 4x mean of the datasheet's 10-bit conversion of the model at each conversion
    conv_t = np.array([c[0] for ln in data for c in ln.convs])
    conv_mv = np.array([c[2] for ln in data for c in ln.convs], float)
    harness_err = float(np.max(np.abs(conv_mv - 1000 * model_volts(conv_t))))
    if harness_err > HARNESS_MV_TOL:
        res.fail(
            f"the harness fed ADC0 {harness_err:.2f} mV away from the model (allowed {HARNESS_MV_TOL:g})"
        )
    expected = np.array([int(np.sum(adc_code(model_volts([c[0] for c in ln.convs])))) // len(ln.convs)
                         for ln in data])  # fmt: skip
    diff = log.raw - expected
    hist = ", ".join(
        f"{int(k):+d}: {int(n)}" for k, n in zip(*np.unique(diff, return_counts=True), strict=True)
    )
    good = bool(np.all(np.abs(diff) <= RAW_TOL)) and log.raw.max() < 2**ADC_BITS
    res.say(
        f"raw: {len(log)} samples, {int(log.raw.min())}-{int(log.raw.max())} counts; raw - ADC(model) "
        f"per sample {{{hist}}} (allowed +-{RAW_TOL}; ADC0 within {harness_err:.2f} mV of the model)  "
        f"[{_ok(good)}]"
    )
    if not good:
        k = int(np.argmax(np.abs(diff)))
        res.fail(
            f"raw {int(log.raw[k])} at {t_sample[k]:.3f} s is {int(diff[k]):+d} counts from the 10-bit ADC of "
            f"the modelled {model_volts(t_sample[k]):.3f} V ({int(expected[k])}; allowed +-{RAW_TOL})"
        )

    # -- the two-point calibration of vil.calibrate (vil.hardware.trigger_calibration.calibrate_rig, what
    # `python -m vil.calibrate source=<log>` runs) on what a user would record: 1 s of each state
    calib_log, calib_yaml = work / "calibration.log", work / "calibration.yaml"
    rows = []
    for state, (a, b) in CALIB_WINDOWS.items():
        rows.append(f"# mark {state}")
        rows += [f"{ln.t_end:.6f},{ln.text}" for ln, t in zip(data, t_sample, strict=True) if a <= t < b]
    calib_log.write_text("\n".join(rows) + "\n")
    base = replace(load_calibration(ROOT / "conf/calibration" / f"{BASE_RIG}.yaml"), name=CALIB_RIG)
    try:
        calibrate_rig(base, calib_log).save(calib_yaml)
    except ValueError as e:
        res.fail(f"vil.calibrate refused the recording: {e}")
        return res
    rig = load_calibration(calib_yaml)
    t = rig.trigger
    res.say(
        f"calibration: vil.calibrate's calibrate_rig on {CALIB_WINDOWS['open'][1] - CALIB_WINDOWS['open'][0]:g} s "
        f"held open + {CALIB_WINDOWS['closed'][1] - CALIB_WINDOWS['closed'][0]:g} s held closed "
        f"-> open {t.open_reading:.1f}, closed {t.closed_reading:.1f} counts (stroke "
        f"{rig.gripper.stroke * 1e3:g} mm, {_rel(calib_yaml)})"
    )
    w_cal = rig.width(log.raw) * 1e3
    w_script = scripted_width_mm(t_sample)
    # the two-point line through the model's own open / closed voltages, at each sample's conversions
    v_open, v_closed = sensor_volts(D_OPEN_CM), sensor_volts(D_CLOSED_CM)
    v_mean = np.array([np.mean(model_volts([c[0] for c in ln.convs])) for ln in data])
    w_line = np.clip((v_mean - v_closed) / (v_open - v_closed), 0, 1) * STROKE_MM
    res.say(f"widths (mm): {'hold':<18}{'scripted':>9}{'calibration':>13}{'max |diff|':>12}  (allowed)")
    for name, a, b, w in holds():
        m = (t_sample >= a) & (t_sample < b)
        if not m.any():
            continue
        err = float(np.max(np.abs(w_cal[m] - w)))
        if name in ("open", "closed"):
            tol, ok = f"{HOLD_TOL_MM:g}", err <= HOLD_TOL_MM
            if not ok:
                res.fail(f"held {name} ({a:g}-{b:g} s) the calibration says {np.mean(w_cal[m]):.2f} mm, "
                         f"scripted {w:g} mm (allowed +-{HOLD_TOL_MM:g})")  # fmt: skip
        res.say(
            f"             {name + f' {a:g}-{b:g} s':<18}{w:>9.1f}{np.mean(w_cal[m]):>13.2f}{err:>12.2f}  "
            + (
                f"({tol})  [{_ok(ok)}]"
                if name in ("open", "closed")
                else "(not a calibrated state: see below)"
            )
        )
    line_err = np.abs(w_cal - w_line)
    k = int(np.argmax(line_err))
    good = float(line_err[k]) <= LINE_TOL_MM
    nonlin = np.abs(w_line - w_script)
    j = int(np.argmax(nonlin))
    res.say(
        f"             every sample vs the model's two-point line: max |diff| {line_err[k]:.2f} mm at "
        f"{t_sample[k]:.3f} s (allowed {LINE_TOL_MM:g})  [{_ok(good)}]"
    )
    res.say(
        f"             the two-point map itself (a line in the reading; the sensor is 1/(d + {SENSOR_D0_CM:.3f} cm)) "
        f"is off the scripted width by up to {nonlin[j]:.1f} mm mid-stroke ({w_line[j]:.1f} for {w_script[j]:.1f} "
        f"mm scripted, at {t_sample[j]:.3f} s): the model's nonlinearity, not the firmware's"
    )
    if not good:
        res.fail(
            f"calibration width {w_cal[k]:.2f} mm at {t_sample[k]:.3f} s is {w_cal[k] - w_line[k]:+.2f} mm off "
            f"the two-point line of the modelled voltages ({w_line[k]:.2f} mm; allowed +-{LINE_TOL_MM:g})"
        )
    return res


def calibrate_cli(work: Path) -> str | None:
    """The entry point a user runs, `python -m vil.calibrate source=<log>`, on the real firmware's
    recording: it must write the readings calibrate_rig gave (None) or the failure is returned."""
    from vil.hardware.calibration import load_calibration

    log, want, out = work / "calibration.log", work / "calibration.yaml", work / "calibration_cli.yaml"
    out.unlink(missing_ok=True)
    cmd = [
        sys.executable,
        "-m",
        "vil.calibrate",
        f"rig={CALIB_RIG}",
        f"source={log}",
        f"base={BASE_RIG}",
        f"out={out}",
    ]
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p),
    }
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
    if r.returncode:
        tail = (r.stderr or r.stdout).strip().splitlines()
        return f"python -m vil.calibrate refused the recording: {tail[-1] if tail else r.returncode}"
    got, exp = load_calibration(out).trigger, load_calibration(want).trigger
    print(f"calibration: python -m vil.calibrate source={_rel(log)}: {r.stdout.strip().splitlines()[0]}")
    if got != exp:
        return f"python -m vil.calibrate wrote {got}, calibrate_rig {exp}"
    return None


# ========================================================================================= self-test
@dataclass(frozen=True)
class Broken:
    name: str
    what: str
    patches: tuple[tuple[str, str], ...]  # (exact text of the sketch, its replacement): each must occur once


BROKEN = (
    Broken("wrong rate", "the sample period 2 % long, the header still hz=40",
           (("next_us += PERIOD_US;", "next_us += PERIOD_US + PERIOD_US / 50;"),)),
    Broken("swapped field order", "'<raw>,<device_us>' instead of '<device_us>,<raw>'",
           (("  Serial.print(t);\n  Serial.print(',');\n  Serial.println(sum / OVERSAMPLE);",
             "  Serial.print(sum / OVERSAMPLE);\n  Serial.print(',');\n  Serial.println(t);"),)),
    Broken("sum, not mean", "raw is the sum of the 4 conversions",
           (("Serial.println(sum / OVERSAMPLE);", "Serial.println(sum);"),)),
    Broken("compiler warning", "an unused variable in loop()",
           (("  long sum = 0;\n", "  long sum = 0;\n  int unused_count = 0;\n"),)),
)  # fmt: skip


def broken_sketch(src: str, broken: Broken) -> str:
    """The sketch's text with a Broken's patches applied; refuses a patch that does not apply exactly once."""
    for old, new in broken.patches:
        n = src.count(old)
        if n != 1:
            raise ValueError(
                f"broken firmware ({broken.name}): the patch's text occurs {n} times in {_rel(SKETCH)}, not once "
                f"(the sketch changed: update BROKEN in hardware/check_firmware.py): {old!r}"
            )
        src = src.replace(old, new)
    return src


# ============================================================================================== main
@dataclass
class Firmware:
    res: Result | None  # None: it did not build
    build_error: str | None
    flash: int = 0
    ram: int = 0
    capture: Capture | None = None


def check_firmware(ino: Path, b: Board, core: Path, exe: Path, out: Path) -> Firmware:
    try:
        elf = build_sketch(ino, b, core, out)
    except BuildFailed as e:
        return Firmware(None, str(e))
    flash, ram = memory_use(elf)
    cap = simulate(exe, elf, out, SIM_SECONDS, b.f_cpu)
    return Firmware(check_capture(cap, out), None, flash, ram, cap)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD)
    ap.add_argument("--no-self-test", action="store_true", help="skip the broken builds")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    try:
        tl = tools()
    except ToolMissing as e:
        print(f"firmware check: {e}", file=sys.stderr)
        return 2
    b = board()
    build = args.build_dir.resolve()
    print(f"== firmware check: {_rel(SKETCH)} on an {b.mcu} (Arduino Nano, {b.f_cpu / 1e6:g} MHz) ==")
    print(
        f"toolchain: avr-gcc {tl['avr-gcc version']}, Arduino AVR core {tl['core version']} ({AVR_CORE}), "
        f"libsimavr {tl['simavr version']}"
    )
    try:
        core, how = build_core(b, build)
        exe = build_harness(build)
    except BuildFailed as e:
        print(f"FAIL: {e}")
        return 1
    print(f"core: {how}")
    print(f"harness: {_rel(HARNESS_SRC)} -> {_rel(exe)}")

    fw = check_firmware(SKETCH, b, core, exe, build / SKETCH.stem)
    if fw.res is None:
        print(f"FAIL: {fw.build_error}")
        return 1
    cap = fw.capture
    print(f"sketch: compiled with {' '.join(SKETCH_WARNINGS)}: no warnings")
    print(
        f"flash: {fw.flash} bytes of {b.flash_max} ({100 * fw.flash / b.flash_max:.1f} %); "
        f"RAM: {fw.ram} bytes of {b.ram_max} ({100 * fw.ram / b.ram_max:.1f} %) for globals, the stack has the rest"
    )
    print(
        f"simulation: {cap.sim_s:.3f} s simulated in {cap.wall_s:.1f} s: {len(cap.lines)} lines, "
        f"{len(cap.raw)} bytes on UART0, {cap.n_conversions} ADC conversions "
        f"(capture: {_rel(build / SKETCH.stem / 'capture.txt')})"
    )
    print("pull (width, mm): " + ", ".join(f"{w:g} at {t:g} s" for t, w in PULL))
    for line in fw.res.report:
        print(line)
    if fw.res.failures:
        print("FAIL: the firmware is rejected:")
        for f in fw.res.failures:
            print(f"  - {f}")
        return 1
    cli = calibrate_cli(build / SKETCH.stem)
    if cli:
        print(f"FAIL: {cli}")
        return 1
    print("firmware: PASS")

    if not args.no_self_test:
        print("self-test: broken copies of the sketch must be rejected")
        src = SKETCH.read_text()
        uncaught = []
        for br in BROKEN:
            try:
                text = broken_sketch(src, br)
            except ValueError as e:
                print(f"FAIL: {e}")
                return 1
            d = build / "broken" / re.sub(r"\W+", "_", br.name)
            d.mkdir(parents=True, exist_ok=True)
            ino = d / SKETCH.name
            ino.write_text(text)
            got = check_firmware(ino, b, core, exe, d)
            if got.res is None:
                first = next((ln for ln in got.build_error.splitlines() if "error:" in ln), got.build_error)
                why = f"build failed: {first.strip()}"
            elif got.res.failures:
                more = f" (+{len(got.res.failures) - 1} more)" if len(got.res.failures) > 1 else ""
                why = got.res.failures[0] + more
            else:
                why = None
                uncaught.append(br.name)
            print(
                f"  broken firmware ({br.name}: {br.what}): " + (f"rejected ({why})" if why else "NOT CAUGHT")
            )
        if uncaught:
            print(f"FAIL: the check passed broken firmware: {', '.join(uncaught)}")
            return 1
    print(f"firmware check passed in {time.perf_counter() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
