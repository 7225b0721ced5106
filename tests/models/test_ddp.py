"""Data-parallel training through the real CLI: two CPU processes (gloo) against one, same global batch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[2]


def _train(root: Path, out: Path, *extra: str) -> dict:
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "HYDRA_FULL_ERROR": "1"}
    cmd = [sys.executable, "-m", "vil.train", f"paths.root_dir={root}", f"run_dir={out}", "preset=smoke",
           "experiment=act", "trainer.accelerator=cpu", "trainer.precision=32-true", "trainer.max_steps=30",
           "trainer.batch_size=8", "trainer.steps_per_epoch=15", "trainer.ckpt_every=15",
           "trainer.progress=false", "threads=1", *extra]  # fmt: skip
    p = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return json.loads((out / "metrics.json").read_text())


def test_two_ddp_processes_train_like_one_at_the_same_global_batch(smoke_data_root, tmp_path):
    one = _train(smoke_data_root, tmp_path / "one")
    two = _train(smoke_data_root, tmp_path / "two", "trainer.devices=2", "trainer.strategy=ddp")
    assert one["world_size"] == 1 and two["world_size"] == 2
    assert two["ddp_weights_in_sync"] is True  # every rank ends with bit-identical weights
    assert two["global_step"] == one["global_step"] == 30
    # the final loss: validation L1 on fixed frames (z = 0, no dropout). The last training batch's loss
    # is the same samples split across processes, but its CVAE and dropout noise differ from one
    # process's draws (measured 13.1 against 13.5 once and 16.0 against 12.9 another time): not compared
    print(f"val/l1: one process {one['val/l1']:.4f}, two processes {two['val/l1']:.4f}")
    assert abs(two["val/l1"] - one["val/l1"]) <= 0.05 * one["val/l1"], (one["val/l1"], two["val/l1"])
    assert all(abs(m["train/loss"]) < 1e6 for m in (one, two))
    # rank 0 alone wrote the run: one policy, loadable like any other
    blob = torch.load(tmp_path / "two" / "policy.pt", map_location="cpu", weights_only=False)
    assert blob["global_step"] == 30 and not list((tmp_path / "two").glob("*.partial*"))


def _rank(rank: int, port: int, out: str) -> None:
    import torch.distributed as dist

    from vil.models.lit import all_ranks_finite

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)

    def reduce_min(t):
        dist.all_reduce(t, op=dist.ReduceOp.MIN)
        return t

    loss = torch.tensor(float("nan") if rank == 1 else 1.0)  # only rank 1 sees the NaN
    answers = [
        all_ranks_finite({"loss": loss}, reduce_min),
        all_ranks_finite({"loss": torch.tensor(2.0)}, reduce_min),
    ]
    Path(out, f"rank{rank}.json").write_text(json.dumps(answers))
    dist.destroy_process_group()


def test_a_nan_on_one_rank_stops_every_rank(tmp_path):
    """Over a real gloo process group: both ranks see rank 1's NaN (so all raise together, none hangs in
    the next all-reduce), and both see a finite step as finite."""
    import socket

    import torch.multiprocessing as tmp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tmp.start_processes(_rank, args=(port, str(tmp_path)), nprocs=2, join=True, start_method="spawn")
    assert [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)] == [[False, True]] * 2
