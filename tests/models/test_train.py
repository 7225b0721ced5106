"""Training on the smoke dataset: overfitting, cache equivalence, resume, reload, evaluation."""

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch

from vil.data.dataset import load_dataset_info
from vil.evaluate.job import run_eval
from vil.models.policy_io import build_policy, load_policy
from vil.training.datamodule import EpisodeDataModule
from vil.training.fit import train


def test_overfits_two_episodes(train_cfg):
    """Normalised L1 (z = 0) on the two training episodes falls below 10 % of a mean-chunk predictor's."""
    cfg = train_cfg(
        "experiment=vil",
        "loader.train_split=1.0",
        "trainer.max_steps=600",
        "policy.hidden=64",
        "policy.ff=128",
        "policy.dropout=0.0",
        "policy.kl_weight=1.0",
        "policy.optimizer.lr=1e-3",
        "trainer.steps_per_epoch=600",
        "trainer.ckpt_every=600",
    )
    train(cfg)
    policy, norm, run = load_policy(cfg.run_dir)
    info = load_dataset_info(cfg.data.dir)
    dm = EpisodeDataModule(
        info,
        {c: c for c in policy.encoder.cameras},
        run["policy"]["chunk_size"],
        norm,
        {c: policy.encoder.backbone_for(c) for c in policy.encoder.cameras},
        train_split=1.0,
        val_frames_per_episode=50,
    )
    dm.setup()
    norm.load_state_dict(torch.load(Path(cfg.run_dir) / "policy.pt", weights_only=False)["normalizer"])
    errs, base = [], []
    store = dm.train_store
    mean_chunk = None
    batches = list(dm.val_dataloader())
    allact = torch.cat([b["actions"] for b in batches])
    allpad = torch.cat([b["is_pad"] for b in batches])
    w = (~allpad).unsqueeze(-1).float()
    mean_chunk = (allact * w).sum(0) / w.sum(0).clamp_min(1)
    for b in batches:
        pred = policy.predict(b["obs"], b["qpos"], dm.kinds())
        v = (~b["is_pad"]).unsqueeze(-1).float()
        errs.append(((pred - b["actions"]).abs() * v).sum().item() / (v.sum().item() * pred.shape[-1]))
        base.append(
            ((mean_chunk[None] - b["actions"]).abs() * v).sum().item() / (v.sum().item() * pred.shape[-1])
        )
    ratio = np.mean(errs) / np.mean(base)
    assert store.n_frames == 800
    assert ratio < 0.10, f"L1 {np.mean(errs):.3f} vs mean-chunk {np.mean(base):.3f} (ratio {ratio:.2%})"


def test_cached_features_give_the_same_loss_as_live(train_cfg):
    cfg = train_cfg("experiment=vil")
    info = load_dataset_info(cfg.data.dir)
    from vil.core.config import to_dict
    from vil.models.policy_io import encoder_config

    resolved = to_dict(cfg)
    resolved["encoder_resolved"] = encoder_config(cfg)
    policy, norm = build_policy(resolved, info.state_dim, info.action_dim)
    policy.eval()
    enc = policy.encoder
    slots = {c: c for c in enc.cameras}
    bbs = {c: enc.backbone_for(c) for c in enc.cameras}
    cached = EpisodeDataModule(info, slots, 20, norm, bbs, cache_features=True)
    cached.setup()
    live = EpisodeDataModule(info, slots, 20, norm, bbs, cache_features=False)
    live.setup()
    assert set(cached.kinds().values()) == {"trunk"} and set(live.kinds().values()) == {"image"}
    assert list((Path(cfg.data.dir) / "features").glob("*.npy"))
    bc, bl = next(iter(cached.val_dataloader())), next(iter(live.val_dataloader()))
    torch.manual_seed(0)
    lc = policy(bc, cached.kinds())["loss"]
    torch.manual_seed(0)
    ll = policy(bl, live.kinds())["loss"]
    assert lc.item() == pytest.approx(ll.item(), rel=2e-3)  # fp16 cache
    assert torch.allclose(
        policy.predict(bc["obs"], bc["qpos"], cached.kinds()),
        policy.predict(bl["obs"], bl["qpos"], live.kinds()),
        atol=5e-3,
    )


def test_a_changed_config_is_trained_afresh_and_the_old_run_kept_aside(train_cfg, caplog):
    """A longer budget is another run (its cosine schedule differs from step 0): the 10-step run moves
    to _superseded/ instead of being resumed into a schedule no uninterrupted run would follow, and
    the move is logged as a warning. (Resuming an interrupted run of the same config:
    tests/models/test_resume.py.)"""
    cheap = ("experiment=act", "freeze_backbones=true", "trainer.ckpt_every=5")
    first = train(train_cfg(*cheap, "trainer.max_steps=10"))
    assert first["global_step"] == 10 and first["resumed_from"] is None
    cfg = train_cfg(*cheap, "trainer.max_steps=20")
    second = train(cfg)
    assert second["resumed_from"] is None and second["global_step"] == 20
    assert second["config_fingerprint"] != first["config_fingerprint"]
    run = Path(cfg.run_dir)
    (old,) = (run.parent / "_superseded").glob(f"{run.name}@{first['config_fingerprint']}")
    (moved,) = [r for r in caplog.records if r.name == "vil.training.runs"]
    assert moved.levelno == logging.WARNING and moved.getMessage().endswith(f"moved to {old}")
    assert json.loads((old / "metrics.json").read_text())["global_step"] == 10
    assert torch.load(old / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 10
    ck = run / "checkpoints"
    assert (ck / "last.ckpt").exists() and (ck / "best.ckpt").exists()
    assert torch.load(ck / "last.ckpt", weights_only=False)["global_step"] == 20
    caplog.set_level(logging.INFO, logger="vil.training.fit")  # progress: INFO, shown with verbose=true
    again = train(cfg)  # the same config again: finished, not retrained
    assert f"{run}: finished before with this configuration (step 20), not retrained" in caplog.text
    assert again["global_step"] == 20 and again["config_fingerprint"] == second["config_fingerprint"]


def test_reload_from_the_run_folder_reproduces_the_chunk(train_cfg):
    cfg = train_cfg("experiment=act", "trainer.max_steps=6")
    m = train(cfg)
    assert "trained" in m["weights"] and "random-init" in m["weights"]
    a, norm_a, _ = load_policy(cfg.run_dir)
    b, norm_b, run = load_policy(cfg.run_dir, "last")
    obs = {c: torch.rand(1, 3, 48, 64) for c in a.encoder.cameras}
    q = torch.randn(1, 14)
    assert torch.equal(a.predict(obs, q), b.predict(obs, q))
    assert torch.equal(norm_a.action_std, norm_b.action_std)
    saved = (Path(cfg.run_dir) / "config.yaml").read_text()
    assert "random-init" in saved and "shared_resnet18" in saved


def test_eval_writes_metrics(train_cfg, compose_cfg):
    cfg = train_cfg("experiment=vil", "trainer.max_steps=4")
    train(cfg)
    ecfg = compose_cfg(
        "eval",
        f"run_dir={cfg.run_dir}",
        "n_trials=2",
        "max_steps=40",
        "viewpoints=[same,symmetric]",
        "progress=false",
        preset=None,
        root=None,
    )
    res = run_eval(ecfg)
    m = json.loads((Path(cfg.run_dir) / "eval" / "symmetric" / "metrics.json").read_text())
    assert m["slot_to_camera"]["left"] == "right" and m["slot_to_camera"]["wrist"] == "wrist"
    assert [e["seed"] for e in m["episodes"]] == [1000, 1001]
    assert m["protocol"]["query_every"] == 35 and m["episodes"][0]["queries"] == 2  # steps 0 and 35
    assert 0 <= m["wilson95"][0] <= m["success_rate"] <= m["wilson95"][1] <= 1
    assert res["same"]["episodes"][0]["steps"] == 40
    # the feature-ablation probe: its own folder and protocol, not mistaken for the finished plain run
    ecfg = compose_cfg("eval", f"run_dir={cfg.run_dir}", "n_trials=1", "max_steps=40", "viewpoints=[same]",
                       "ablate=[exocentric]", "videos=0", "progress=false", preset=None, root=None)  # fmt: skip
    ab = run_eval(ecfg)["same"]
    assert ab["protocol"]["ablate"] == ["left"] and ab["n"] == 1
    assert (Path(cfg.run_dir) / "eval" / "ablate-left" / "same" / "metrics.json").is_file()
    assert (
        "ablate"
        not in json.loads((Path(cfg.run_dir) / "eval" / "same" / "metrics.json").read_text())["protocol"]
    )


def test_wandb_logger_runs_offline_without_a_key(train_cfg, monkeypatch):
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("WANDB_DIR", str(Path(train_cfg().run_dir)))
    monkeypatch.setenv("WANDB_SILENT", "true")
    import wandb

    try:
        cfg = train_cfg("experiment=vil", "trainer.max_steps=2", "logger=wandb")
        train(cfg)
        first = list(Path(cfg.run_dir).rglob("offline-run-*"))
        assert first, "no offline wandb run folder"
        assert wandb.run is None  # the run is finished with its training, not left open
        # a second training in the same process (a sweep's next cell) gets a run of its own
        cfg2 = train_cfg("experiment=vil", "trainer.max_steps=2", "logger=wandb", "seed=1")
        train(cfg2)
        second = list(Path(cfg2.run_dir).rglob("offline-run-*"))
        assert second and {f.name for f in second}.isdisjoint({f.name for f in first})
    finally:
        wandb.teardown()  # its service process would otherwise live (and sample) until pytest exits


@pytest.mark.slow  # records a two-camera dataset: ~55 s alone (`make test-all`)
def test_leaky_validation_is_opt_in_and_reads_the_other_view(compose_cfg):
    """`loader.val_exocentric=right` validates on the right camera; training still reads `left`."""
    from vil.data.demos import run_collect

    ccfg = compose_cfg("collect", "data.extra_cameras=[right]", "data.num_episodes=2")
    tcfg = compose_cfg(
        "train",
        "experiment=vil",
        "data.extra_cameras=[right]",
        "data.name=scripted_left_48x64",
        "loader.val_exocentric=right",
        "trainer.max_steps=2",
    )
    run_collect(ccfg)
    train(tcfg)
    saved = (Path(tcfg.run_dir) / "config.yaml").read_text()
    assert "val_cameras:\n    wrist: wrist\n    left: right" in saved
    assert len(list((Path(ccfg.data.dir) / "features").glob("left-*.npy"))) == 1
    assert len(list((Path(ccfg.data.dir) / "features").glob("right-*.npy"))) == 1


def test_checkpoints_store_trained_weights_and_check_rebuilt_frozen_trunks(train_cfg):
    """Frozen trunks are rebuilt from the config and checked by digest, not stored (vil/models/frozen.py)."""
    from vil.models.frozen import FrozenMismatch

    cfg = train_cfg("experiment=vil", "trainer.max_steps=4")
    train(cfg)
    run = Path(cfg.run_dir)
    policy, _, _ = load_policy(run)
    n_all = sum(p.numel() for p in policy.parameters())
    n_trained = sum(p.numel() for p in policy.parameters() if p.requires_grad)
    assert n_trained < 0.2 * n_all  # the smoke `vil` is mostly frozen trunks
    for f in (run / "policy.pt", run / "checkpoints" / "last.ckpt"):
        assert f.stat().st_size < 4 * (3 * n_trained + 0.05 * n_all), f  # weights + Adam moments, no trunks
    obs = {c: torch.rand(1, 3, 48, 64) for c in policy.encoder.cameras}
    q = torch.randn(1, 14)
    ref = policy.predict(obs, q)

    # a file that still holds the frozen tensors (the old format) loads as before
    blob = torch.load(run / "policy.pt", weights_only=False)
    full = {**blob, "state_dict": policy.state_dict()}
    full.pop("frozen")
    torch.save(full, run / "policy.pt")
    assert torch.equal(load_policy(run)[0].predict(obs, q), ref)

    # a rebuilt trunk that differs from the trained one is refused, not silently used
    torch.save({**blob, "frozen": {**blob["frozen"], "digest": "0" * 32}}, run / "policy.pt")
    with pytest.raises(FrozenMismatch, match="differ"):
        load_policy(run)
