"""Exact resume: a real `python -m vil.train` killed with SIGKILL and rerun (the same command) ends with
the weights of an uninterrupted run, bit for bit, at the default precision (`auto`).

The kills are timed from outside, by polling the run folder (no test hook in the code): `config.yaml`
is written after the data set-up, before the first step; `checkpoints/last.ckpt` every `ckpt_every`
steps (atomically, Lightning writes a temporary file and renames it); with `ckpt_every` = half of
`steps_per_epoch`, a checkpoint at an odd multiple is mid-epoch and one at an even multiple is written
at the epoch's last step, right before its validation starts (validation is made long enough, many
frames, for a kill right after that checkpoint to land inside it). One run folder is killed at each
point in turn, each attempt resuming from the checkpoint the previous one left, then run to the end:
if any restart were inexact the final weights would differ.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[2]
STEPS, EPOCH, EVERY = 40, 10, 5
CHEAP = ("freeze_backbones=true",)  # frozen trunks: feature cache, small checkpoints (the make-test variant)


def _cmd(root: Path, out: Path, extra: tuple[str, ...]) -> list[str]:
    return [
        sys.executable,
        "-m",
        "vil.train",
        f"paths.root_dir={root}",
        f"paths.output_dir={out}",
        "preset=smoke",
        "experiment=act",
        "threads=1",
        f"trainer.max_steps={STEPS}",
        f"trainer.steps_per_epoch={EPOCH}",
        f"trainer.ckpt_every={EVERY}",
        "loader.val_frames_per_episode=400",  # every frame: a validation long enough to kill it in
        *extra,
    ]


def _env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}


def _ckpt_step(f: Path) -> int | None:
    try:
        return int(torch.load(f, map_location="cpu", mmap=True, weights_only=True)["global_step"])
    except (FileNotFoundError, RuntimeError, EOFError, KeyError):
        return None


def _kill_when(cmd: list[str], run: Path, ready, delay: float, log: Path, timeout: float = 300) -> None:
    """Start `cmd`, SIGKILL it once `ready(run)` holds (plus `delay` seconds)."""
    with open(log, "ab") as fh:
        p = subprocess.Popen(cmd, cwd=REPO, env=_env(), stdout=fh, stderr=subprocess.STDOUT)
        t0 = time.monotonic()
        try:
            while not ready(run):
                if p.poll() is not None:
                    raise AssertionError(
                        f"run ended (rc {p.returncode}) before the kill point:\n{log.read_text()}"
                    )
                if time.monotonic() - t0 > timeout:
                    raise AssertionError(f"kill point not reached in {timeout} s:\n{log.read_text()}")
                time.sleep(0.01)
            time.sleep(delay)
        finally:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == -signal.SIGKILL, f"run was not killed (rc {p.returncode}):\n{log.read_text()}"


def _run(cmd: list[str], log: Path) -> None:
    with open(log, "ab") as fh:
        r = subprocess.run(cmd, cwd=REPO, env=_env(), stdout=fh, stderr=subprocess.STDOUT, timeout=600)
    assert r.returncode == 0, log.read_text()


def _new_ckpt(after: int, parity: int | None = None):
    """A last.ckpt past step `after` (at an even/odd multiple of EVERY when `parity` is 0/1)."""
    seen: list = [None]

    def ready(run: Path) -> bool:
        f = run / "checkpoints" / "last.ckpt"
        try:
            st = f.stat()
        except FileNotFoundError:
            return False
        if (st.st_ino, st.st_mtime_ns) == seen[0]:  # the file is read again only when it was replaced
            return False
        seen[0] = (st.st_ino, st.st_mtime_ns)
        s = _ckpt_step(f)
        return s is not None and s > after and (parity is None or (s // EVERY) % 2 == parity)

    return ready


def _steps_past_mid_epoch_ckpt(after: int):
    """~2 steps past a mid-epoch last.ckpt: waits for two checkpoints and kills 0.4 of their interval
    after the second (an odd multiple of EVERY), well before the next one."""
    new, times, deadline = _new_ckpt(after), [], [None]

    def ready(run: Path) -> bool:
        if deadline[0] is not None:
            return time.monotonic() >= deadline[0]
        if new(run):
            times.append(time.monotonic())
            s = _ckpt_step(run / "checkpoints" / "last.ckpt")
            if len(times) >= 2 and (s // EVERY) % 2 == 1:
                deadline[0] = times[-1] + 0.4 * (times[-1] - times[-2])
        return False

    return ready


def _weights(run: Path) -> dict[str, torch.Tensor]:
    blob = torch.load(run / "policy.pt", map_location="cpu", weights_only=True)
    assert blob["global_step"] == STEPS
    return {**blob["state_dict"], **{f"normalizer.{k}": v for k, v in blob["normalizer"].items()}}


def _assert_bit_identical(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    differ = [k for k in a if a[k].dtype != b[k].dtype or not torch.equal(a[k], b[k])]
    assert not differ, f"{len(differ)} of {len(a)} tensors differ after resuming, e.g. {differ[:5]}"


def _killed_and_resumed(root: Path, tmp: Path, extra: tuple[str, ...], points: list[str]) -> None:
    ref_out, out = tmp / "ref", tmp / "killed"
    rel = Path("train/act/transfer_cube/seed0")
    _run(_cmd(root, ref_out, extra), tmp / "ref.log")
    cmd, run, log = _cmd(root, out, extra), out / rel, tmp / "killed.log"
    done = 0  # the step of the checkpoint the next attempt resumes from
    for point in points:
        if point == "before_first_checkpoint":
            _kill_when(cmd, run, lambda r: (r / "config.yaml").exists(), 0.0, log)
            assert not (run / "checkpoints" / "last.ckpt").exists(), "killed after the first checkpoint"
        elif point == "right_after_checkpoint":
            _kill_when(cmd, run, _new_ckpt(done), 0.0, log)
        elif point == "during_validation":  # the epoch's last step's checkpoint, then validation
            first = not (run / "checkpoints" / "best.ckpt").exists()
            _kill_when(cmd, run, _new_ckpt(done, parity=0), 0.0, log)
            # best.ckpt is written when a validation ends: none yet, so this one was cut short
            assert not first or not (run / "checkpoints" / "best.ckpt").exists(), "killed after validation"
        elif point == "mid_epoch":  # a few steps past a mid-epoch checkpoint, before the epoch ends
            _kill_when(cmd, run, _steps_past_mid_epoch_ckpt(done), 0.0, log)
            step = _ckpt_step(run / "checkpoints" / "last.ckpt")
            assert step is not None and (step // EVERY) % 2 == 1, f"killed at an epoch end (step {step})"
        else:
            raise ValueError(point)
        done = _ckpt_step(run / "checkpoints" / "last.ckpt") or 0
        assert done < STEPS, f"{point}: the run got to its end before the kill"
    _run(cmd, log)
    _assert_bit_identical(_weights(ref_out / rel), _weights(run))
    m, ref = (json.loads((r / "metrics.json").read_text()) for r in (run, ref_out / rel))
    assert m["resumed_from"].endswith("last.ckpt")
    # the fit clock: every attempt that left a checkpoint counts, with the seconds it trained up to it
    assert ref["fit_attempts"] == 1 and 0.5 < ref["fit_seconds_all_attempts"] / ref["fit_seconds"] < 1.5
    assert m["fit_attempts"] == 1 + sum(p != "before_first_checkpoint" for p in points)
    assert m["fit_seconds_all_attempts"] > m["fit_seconds"] * 1.05, (
        m["fit_seconds_all_attempts"],
        m["fit_seconds"],
    )


def test_killed_mid_epoch_and_in_validation_resumes_bit_identical(smoke_data_root, tmp_path):
    _killed_and_resumed(smoke_data_root, tmp_path, CHEAP, ["during_validation", "mid_epoch"])


@pytest.mark.slow
def test_killed_at_every_point_resumes_bit_identical(smoke_data_root, tmp_path):
    """All four kill points, in one run folder, with trained ResNet18 trunks (ACT as in Table I)."""
    points = ["before_first_checkpoint", "during_validation", "mid_epoch", "right_after_checkpoint"]
    _killed_and_resumed(smoke_data_root, tmp_path, (), points)
