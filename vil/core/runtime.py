"""What the machine can do, and the numeric precision that follows from it.
`trainer.precision: auto` trains in `bf16-mixed` only where the device computes bfloat16 natively (a CPU
with `avx512_bf16` or `amx_bf16`, a CUDA GPU of compute capability >= 8.0), in `16-mixed` on a CUDA GPU
without bf16 and in `32-true` elsewhere (on an AVX2 CPU bf16 is emulated: a quick `act` step took 17.9 s
in it against 1.17 s in fp32; MPS and others get `32-true` too); an explicit `trainer.precision` always
wins. `resolve_precision` is a pure function of a `DeviceCaps` record, so the rule is tested for every
kind of machine without one, and `device_caps()` reads the record off this one. Beside it: the
accelerator and device defaults, a run's provenance (machine, git state, SLURM job) and child processes
that die with their parent. User guide: docs/configs.md (Trainer)."""

from __future__ import annotations

import logging
import platform
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = [
    "DeviceCaps",
    "PRECISIONS",
    "device_caps",
    "resolve_accelerator",
    "resolve_precision",
    "precision_for",
    "provenance",
    "default_device",
    "git_state",
    "slurm_job_id",
    "die_with_parent",
    "watch_parent",
    "module_device",
]

log = logging.getLogger(__name__)

# Lightning's precision names this project accepts, plus the rule
PRECISIONS = ("auto", "32-true", "bf16-mixed", "16-mixed", "bf16-true", "16-true", "64-true")
NATIVE_BF16_CPU_FLAGS = ("avx512_bf16", "amx_bf16")


@dataclass(frozen=True)
class DeviceCaps:
    """The facts about one training device that decide its precision."""

    kind: str  # "cpu" | "cuda" | "mps" | ...
    name: str = ""  # CPU model / GPU name, for the record
    cpu_capability: str = ""  # torch.backends.cpu.get_cpu_capability(): "AVX2", "AVX512", ...
    cpu_flags: frozenset[str] = field(default_factory=frozenset)
    cuda_bf16: bool = False  # torch.cuda.is_bf16_supported() (compute capability >= 8.0)

    def native_bf16(self) -> bool:
        if self.kind == "cpu":
            return any(f in self.cpu_flags for f in NATIVE_BF16_CPU_FLAGS)
        if self.kind == "cuda":
            return self.cuda_bf16
        return False

    def describe(self) -> str:
        if self.kind == "cpu":
            native = sorted(f for f in self.cpu_flags if f in NATIVE_BF16_CPU_FLAGS)
            return f"cpu ({self.cpu_capability or '?'}; native bf16: {', '.join(native) or 'none'})"
        return f"{self.kind} ({self.name or '?'}; bf16: {'yes' if self.cuda_bf16 else 'no'})"


def resolve_precision(requested: str, caps: DeviceCaps) -> tuple[str, str]:
    """(Lightning precision, the reason) for `requested` on a device with `caps`. Pure."""
    req = str(requested)
    if req not in PRECISIONS:
        raise ValueError(f"trainer.precision={req!r}; valid: {list(PRECISIONS)}")
    if req != "auto":
        return req, f"set explicitly to {req}"
    if caps.kind == "cpu":
        if caps.native_bf16():
            return "bf16-mixed", f"auto: {caps.describe()} computes bf16 natively"
        return "32-true", f"auto: {caps.describe()} emulates bf16 (~15-40x slower than fp32), so fp32"
    if caps.kind == "cuda":
        if caps.cuda_bf16:
            return "bf16-mixed", f"auto: {caps.describe()} supports bf16"
        return "16-mixed", f"auto: {caps.describe()} has no bf16, so fp16 mixed precision"
    return "32-true", f"auto: no reduced-precision rule for {caps.kind}, so fp32"


def _cpu_flags() -> frozenset[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:  # not Linux: no flag list, so no native-bf16 claim
        return frozenset()
    for line in text.splitlines():
        if line.startswith(("flags", "Features")):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@lru_cache(maxsize=8)
def device_caps(kind: str = "auto", index: int = 0) -> DeviceCaps:
    """The capabilities of this machine's `kind` device ("auto": CUDA when present, else the CPU)."""
    import torch

    kind = resolve_accelerator(kind)
    if kind == "cuda":
        return DeviceCaps(
            "cuda",
            name=torch.cuda.get_device_name(index),
            cpu_capability=torch.backends.cpu.get_cpu_capability(),
            cpu_flags=_cpu_flags(),
            cuda_bf16=bool(torch.cuda.is_bf16_supported()),
        )
    return DeviceCaps(
        kind, name=_cpu_name(), cpu_capability=torch.backends.cpu.get_cpu_capability(), cpu_flags=_cpu_flags()
    )


def resolve_accelerator(accelerator: str) -> str:
    """Lightning's accelerator name as the device kind it will train on ("auto" -> cuda | mps | cpu)."""
    import torch

    a = str(accelerator)
    if a in ("auto", "gpu"):
        if torch.cuda.is_available():
            return "cuda"
        if a == "auto" and getattr(torch.backends, "mps", None) and torch.backends.mps.is_available():
            return "mps"
        if a == "gpu":
            raise RuntimeError("trainer.accelerator=gpu but no CUDA device is visible; use auto or cpu")
        return "cpu"
    if a not in ("cpu", "cuda", "mps"):
        raise ValueError(f"trainer.accelerator={a!r}; valid: ['auto', 'cpu', 'cuda', 'gpu', 'mps']")
    return a


def default_device():
    """The device training and evaluation use unless told otherwise: CUDA where there is one."""
    import torch

    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def module_device(m):
    """Where a module's first parameter or buffer lives (the CPU for an empty module)."""
    import torch

    for t in (*m.parameters(), *m.buffers()):
        return t.device
    return torch.device("cpu")


_logged: set[tuple[str, str]] = set()


def precision_for(requested: str, accelerator: str = "auto") -> tuple[str, str, DeviceCaps]:
    """(precision, reason, caps) on this machine; logged once per distinct decision."""
    caps = device_caps(accelerator)
    precision, reason = resolve_precision(requested, caps)
    if (precision, reason) not in _logged:
        _logged.add((precision, reason))
        log.info("precision %s (%s)", precision, reason)
    return precision, reason, caps


def provenance(caps: DeviceCaps | None = None) -> dict[str, Any]:
    """Where a result came from: package versions and the device (for metrics / result files)."""
    import importlib.metadata as md

    caps = caps or device_caps()
    versions = {}
    for pkg in ("torch", "lightning", "mujoco", "hydra-core"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    d = asdict(caps)
    d["cpu_flags"] = sorted(f for f in caps.cpu_flags if f.startswith(("avx", "amx")))
    return {"device": d, "versions": versions, "git": git_state()}


def slurm_job_id() -> str | None:
    """The SLURM job this process runs in, as squeue, sacct and scancel name it (`<array job>_<task>`
    for a job array's task, as submitit submits a sweep's cells), else None."""
    import os

    if os.environ.get("SLURM_ARRAY_TASK_ID") and os.environ.get("SLURM_ARRAY_JOB_ID"):
        return f"{os.environ['SLURM_ARRAY_JOB_ID']}_{os.environ['SLURM_ARRAY_TASK_ID']}"
    return os.environ.get("SLURM_JOB_ID")


@lru_cache(maxsize=1)
def git_state() -> dict[str, Any] | None:
    """The source's git commit and whether tracked files differ from it (None outside a checkout).

    Read once per process: a result records the code that started it."""
    import subprocess

    src = Path(__file__).resolve().parents[2]  # the checkout holding vil/core/runtime.py
    if not (src / ".git").exists():
        return None

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(src), *args], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        changed = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(changed)}


def die_with_parent(parent_pid: int) -> bool:
    """In a worker process: end (SIGTERM) the moment its parent process dies, however it died (a SIGKILL
    gives the parent no chance to stop its pool). Linux's prctl(PR_SET_PDEATHSIG); elsewhere a no-op
    (False). `parent_pid`: the parent as the worker was started, to catch a parent dead before the call."""
    import os
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGTERM), 0, 0, 0) != 0:  # 1 = PR_SET_PDEATHSIG
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent_pid:  # the parent died before the call: nobody would send the signal
        os._exit(1)
    return True


def watch_parent(parent_pid: int, interval: float = 1.0) -> None:
    """In a worker: a daemon thread that ends the process (SIGTERM to itself, so handlers run) within
    `interval` seconds of its parent's death. For workers whose parent-death signal does not fire:
    measured with joblib's loky workers under Hydra's launcher, which survived a SIGKILLed parent even
    with PR_SET_PDEATHSIG set."""
    import os
    import signal
    import threading
    import time

    def _watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(5.0)
                os._exit(1)  # a handler that swallowed SIGTERM
            time.sleep(interval)

    threading.Thread(target=_watch, name="vil-watch-parent", daemon=True).start()
