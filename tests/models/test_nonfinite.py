"""Training integrity: a non-finite loss stops the run (step and loss term named), keeps the last
finite checkpoint, writes no policy.pt, and marks the run (and its sweep cell) failed with the reason."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from vil.models.act import ACT
from vil.models.lit import NonFiniteTrainingError
from vil.training.fit import train

REPO = Path(__file__).resolve().parents[2]


def _nan_kl_from(monkeypatch, step: int) -> None:
    """ACT's KL term turns NaN from training step `step` on (validation forwards are not counted)."""
    forward, calls = ACT.forward, [0]

    def poisoned(self, *args, **kwargs):
        out = forward(self, *args, **kwargs)
        if self.training:
            calls[0] += 1
            if calls[0] > step:
                nan = torch.full_like(out["kl"], float("nan"))
                out = {**out, "kl": nan, "loss": out["loss"] + nan}
        return out

    monkeypatch.setattr(ACT, "forward", poisoned)


def test_nan_loss_stops_training_and_keeps_the_last_finite_checkpoint(train_cfg, monkeypatch):
    cfg = train_cfg("experiment=act", "freeze_backbones=true", "trainer.max_steps=20", "trainer.ckpt_every=5")
    _nan_kl_from(monkeypatch, 12)
    with pytest.raises(NonFiniteTrainingError, match=r"non-finite loss at step 12: .*'kl'") as e:
        train(cfg)
    assert e.value.step == 12
    run = Path(cfg.run_dir)
    assert not (run / "policy.pt").exists()
    ck = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ck["global_step"] == 10  # the step-10 checkpoint, not overwritten afterwards
    assert all(torch.isfinite(v).all() for v in ck["state_dict"].values() if v.is_floating_point())
    m = json.loads((run / "metrics.json").read_text())
    assert m["status"] == "failed" and m["failed_step"] == 12 and m["last_checkpoint_step"] == 10
    assert "non-finite loss at step 12" in m["error"] and "kl" in m["error"]


def test_absurd_learning_rate_fails_the_cli_run_with_a_non_zero_exit(smoke_data_root, tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "vil.train", f"paths.root_dir={smoke_data_root}", f"paths.output_dir={out}",
           "preset=smoke", "experiment=act", "freeze_backbones=true", "threads=1", "trainer.max_steps=20",
           "policy.optimizer.lr=1e30"]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode != 0
    assert "non-finite" in r.stdout + r.stderr
    run = out / "train" / "act" / "transfer_cube" / "seed0"
    m = json.loads((run / "metrics.json").read_text())
    assert m["status"] == "failed" and "NonFiniteTrainingError: non-finite" in m["error"], m
    assert not (run / "policy.pt").exists()


def test_a_sweep_cell_whose_training_diverged_is_recorded_failed(train_cfg, tmp_path):
    from vil.cells.cell import RESULT, run_cell

    cfg = train_cfg("+sweep=table1", "experiment=act", "freeze_backbones=true", "trainer.max_steps=10",
                    "policy.optimizer.lr=1e30", f"run_dir={tmp_path}/cell")  # fmt: skip
    res = run_cell(cfg)
    assert res["status"] == "failed" and "NonFiniteTrainingError: non-finite" in res["error"], res
    on_disk = json.loads((Path(cfg.run_dir) / RESULT).read_text())
    assert on_disk["status"] == "failed" and on_disk["error"] == res["error"]
    assert not (Path(cfg.run_dir) / "policy.pt").exists()
