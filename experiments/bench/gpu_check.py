"""The GPU check → experiments/bench/gpu.json

    make gpu-wheels                  # here (network): the wheels a bare GPU machine lacks -> .whl/
    make gpu-check                   # on the GPU machine (no network): installs .whl/, runs everything
    make gpu-check DRY_RUN=1         # the same script on the CPU at smoke size (part of `make test`)

Steps, each timed, all written to one JSON (also to $OUT/gpu.json where $OUT is set):
1. the `gpu`-marked tests (`pytest -m gpu`);
2. a short paper-scale run: scripted episodes at 480x640 with shadows (`preset=paper`), then the
   paper's VIL model (ResNet18 wrists + Swin-T exocentric, frozen: trunk features cached on the GPU)
   for a few hundred steps, and a trainable-trunk ACT cell (live 480x640 frames) for fewer;
   training samples/s, set-up (feature cache) seconds, the precision `auto` picked;
3. a 2-episode evaluation of the VIL run on the training view: control Hz (simulated steps per
   wall second, rendering and policy queries included) and the policy's device.
Backbones are random-init (`weights=random`): the machine has no network for ImageNet weights.

The machine it targets has torch, lightning, timm and h5py but not mujoco, hydra-core, omegaconf,
diffusers or gym-aloha: this file imports only the standard library until it has installed them
from `--wheels` (pip --no-index into a private folder), then runs every step in a subprocess.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
OUT = Path(__file__).resolve().parent / "gpu.json"
NEEDED = ("mujoco", "hydra", "omegaconf", "diffusers", "gym_aloha", "gymnasium", "antlr4", "OpenGL")

# (steps, episodes, eval trials, eval steps) of the real check and of the CPU dry run
SIZES = {
    "gpu": {
        "preset": "paper",
        "episodes": 4,
        "vil_steps": 300,
        "act_steps": 100,
        "trials": 2,
        "eval_steps": None,
    },
    "dry": {"preset": "smoke", "episodes": 2, "vil_steps": 10, "act_steps": 4, "trials": 2, "eval_steps": 40},
}


def install_wheels(wheels: Path, site: Path) -> list[str]:
    """pip-install the wheels of the packages this interpreter lacks into `site` (no network)."""
    missing = [m for m in NEEDED if importlib.util.find_spec(m) is None]
    if not missing:
        return []
    files = sorted(str(p) for p in wheels.glob("*.whl")) if wheels.is_dir() else []
    if not files:
        raise SystemExit(
            f"gpu-check: {missing} are not installed and {wheels} holds no wheels; run `make gpu-wheels` "
            "on a machine with network and bring the folder along"
        )
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--no-compile",
           "--no-cache-dir", "--upgrade", "--target", str(site), *files]  # fmt: skip
    subprocess.run(cmd, check=True)
    return missing


def _env(site: Path | None, threads: int) -> dict[str, str]:
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "PYTHONUNBUFFERED": "1"}
    path = [str(REPO), *([str(site)] if site else []), env.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in path if p)
    env["OMP_NUM_THREADS"] = str(threads)
    return env


def _run(name: str, cmd: list[str], env: dict[str, str], log: Path, timeout: float) -> dict:
    t0 = time.perf_counter()
    with open(log, "a") as fh:
        fh.write(f"\n=== {name}: {' '.join(cmd)}\n")
        fh.flush()
        try:
            p = subprocess.run(cmd, cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT, timeout=timeout)
            rc = p.returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
    step = {"rc": rc, "seconds": round(time.perf_counter() - t0, 2)}
    print(f"gpu-check {name}: rc {rc} in {step['seconds']} s", flush=True)
    return step


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dry-run", action="store_true", help="the CPU at smoke size (make test)")
    ap.add_argument("--wheels", type=Path, default=REPO / ".whl")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--work", type=Path, default=None, help="data and runs (default: a temporary folder)")
    ap.add_argument(
        "--budget", type=float, default=570.0, help="seconds for everything (the 10-minute limit)"
    )
    args = ap.parse_args()
    t_start = time.perf_counter()
    size = SIZES["dry" if args.dry_run else "gpu"]
    site = Path(tempfile.gettempdir()) / "vil-gpu-site"
    installed = [] if args.dry_run else install_wheels(args.wheels, site)
    threads = 2 if args.dry_run else min(8, os.cpu_count() or 1)
    env = _env(site if installed else None, threads)
    work = args.work or Path(tempfile.mkdtemp(prefix="vil-gpu-check-"))
    log = work / "gpu_check.log"
    work.mkdir(parents=True, exist_ok=True)
    py = sys.executable
    where = [f"paths.root_dir={work}", f"preset={size['preset']}"]
    common = [*where, "weights=random", "trainer.progress=false"]
    accel = ["trainer.accelerator=cpu"] if args.dry_run else ["trainer.accelerator=gpu"]
    res: dict = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "mode": "dry-run (CPU, smoke size)" if args.dry_run else "gpu",
        "sizes": size,
        "installed_from_wheels": installed,
        "weights": "random-init (no network for ImageNet weights)",
        "steps": {},
    }

    def left() -> float:
        return max(10.0, args.budget - (time.perf_counter() - t_start))

    s = res["steps"]
    s["device"] = _run("device", [py, "-c", _DEVICE_PY], env, log, 120)
    res["device"] = _read_json_line(log, "DEVICE ")
    gpu_tests = [py, "-m", "pytest", "-m", "gpu", "-q", "-p", "no:cacheprovider", "tests"]
    if not args.dry_run:
        s["gpu_tests"] = _run("gpu tests", gpu_tests, env, log, min(240, left()))
        res["gpu_tests"] = _pytest_counts(log)
    collect = [
        py,
        "-m",
        "vil.collect",
        *where,
        f"data.num_episodes={size['episodes']}",
        f"data.workers={min(4, threads)}",
    ]
    s["collect"] = _run("collect", collect, env, log, left())
    runs = {}
    # vil: frozen trunks, features cached on the training device; act: live frames, trainable ResNet18
    for exp, steps in (("vil", size["vil_steps"]), ("act", size["act_steps"])):
        run_dir = work / "runs" / exp
        train = [py, "-m", "vil.train", *common, *accel, f"experiment={exp}", f"data.num_episodes={size['episodes']}",
                 f"trainer.max_steps={steps}", f"trainer.steps_per_epoch={max(10, steps // 2)}",
                 f"trainer.ckpt_every={steps}", f"run_dir={run_dir}", f"threads={threads}"]  # fmt: skip
        s[f"train_{exp}"] = _run(f"train {exp}", train, env, log, left())
        m = run_dir / "metrics.json"
        if m.exists():
            mj = json.loads(m.read_text())
            runs[exp] = {k: mj.get(k) for k in ("status", "global_step", "samples_per_second", "setup_seconds",
                                               "fit_seconds", "precision", "precision_reason", "n_trainable")}  # fmt: skip
    res["train"] = runs
    ev = [py, "-m", "vil.eval", f"run_dir={work / 'runs' / 'vil'}", "viewpoints=[same]", f"n_trials={size['trials']}",
          "videos=0", "progress=false", f"threads={threads}",
          *([f"max_steps={size['eval_steps']}"] if size["eval_steps"] else [])]  # fmt: skip
    s["eval"] = _run("eval", ev, env, log, left())
    mfile = work / "runs" / "vil" / "eval" / "same" / "metrics.json"
    if mfile.exists():
        m = json.loads(mfile.read_text())
        steps = sum(e["steps"] for e in m["episodes"])
        res["eval"] = {
            "episodes": m["n"],
            "steps": steps,
            "wall_seconds": m["wall_seconds"],
            "control_hz": steps / m["wall_seconds"],
            "policy_device": m.get("device"),
        }
    res["total_seconds"] = round(time.perf_counter() - t_start, 1)
    res["ok"] = all(v["rc"] == 0 for v in s.values()) and all(
        r.get("status") == "done" for r in runs.values()
    )
    res["log_tail"] = log.read_text()[-4000:] if not res["ok"] else ""
    text = json.dumps(res, indent=2)
    out = args.out or (Path(tempfile.gettempdir()) / "gpu_dry.json" if args.dry_run else OUT)
    out.write_text(text)
    if os.environ.get("OUT"):
        (Path(os.environ["OUT"]) / "gpu.json").write_text(text)
        (Path(os.environ["OUT"]) / "gpu_check.log").write_text(log.read_text()[-200_000:])
    print(text)
    sys.exit(0 if res["ok"] else 1)


_DEVICE_PY = r"""
import json, torch
from vil.core.runtime import device_caps, precision_for, provenance
caps = device_caps("auto")
print("DEVICE " + json.dumps({**provenance(caps), "auto_precision": precision_for("auto", "auto")[0],
      "cuda_available": torch.cuda.is_available()}))
"""


def _read_json_line(log: Path, prefix: str) -> dict | None:
    for line in reversed(log.read_text().splitlines()):
        if line.startswith(prefix):
            return json.loads(line[len(prefix) :])
    return None


def _pytest_counts(log: Path) -> dict:
    text = log.read_text().split("=== gpu tests")[-1]
    return {k: int(v) for v, k in re.findall(r"(\d+) (passed|failed|skipped|deselected|error)", text)}


if __name__ == "__main__":
    main()
