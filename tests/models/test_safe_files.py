"""Safe artefacts: policy.pt and checkpoints are read with `torch.load(weights_only=True)`; a file that
needs unpickling (a planted payload, an old pickle) is refused without running it unless trust_pickle."""

from __future__ import annotations

import pathlib
from pathlib import Path

import pytest
import torch

from vil.core.io import UnsafeFileError
from vil.models.policy_io import load_policy
from vil.training.fit import train


class _Payload:
    """Unpickling this writes a marker file: what a malicious policy.pt could do instead."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def test_a_planted_pickle_payload_is_refused_without_running(tmp_path):
    run, marker = tmp_path / "run", tmp_path / "payload-ran"
    run.mkdir()
    torch.save({"config": {}, "state_dict": {"w": torch.zeros(2)}, "x": _Payload(marker)}, run / "policy.pt")
    with pytest.raises(UnsafeFileError, match="arbitrary code") as e:
        load_policy(run)
    assert "trust_pickle=true" in str(e.value) and "GLOBAL exec" in str(e.value)
    assert not marker.exists()  # refused before anything ran
    # the payload is live: with the explicit flag the file is unpickled, and it runs
    with pytest.raises(Exception):  # noqa: B017 (what breaks after the payload ran does not matter)
        load_policy(run, trust_pickle=True)
    assert marker.read_text() == "ran"


def test_run_files_load_without_unpickling_and_old_pickles_only_behind_the_flag(train_cfg):
    cfg = train_cfg("experiment=act", "freeze_backbones=true", "trainer.max_steps=2", "trainer.ckpt_every=2")
    train(cfg)
    run = Path(cfg.run_dir)
    for f in (run / "policy.pt", run / "checkpoints" / "last.ckpt"):
        torch.load(f, map_location="cpu", weights_only=True)  # tensors and plain data only
    q = torch.randn(1, 14)
    policy, _, _ = load_policy(run)
    obs = {c: torch.rand(1, 3, 48, 64) for c in policy.encoder.cameras}
    ref = policy.predict(obs, q)
    assert torch.equal(load_policy(run, "last")[0].predict(obs, q), ref)

    # a file holding a non-plain object (as an older writer might have left) needs the flag
    blob = torch.load(run / "policy.pt", map_location="cpu", weights_only=True)
    blob["config"] = {**blob["config"], "where": pathlib.PurePosixPath(run)}
    torch.save(blob, run / "policy.pt")
    with pytest.raises(UnsafeFileError, match="trust_pickle"):
        load_policy(run)
    assert torch.equal(load_policy(run, trust_pickle=True)[0].predict(obs, q), ref)
