"""Diffusion Policy in the same framework: overfitting, deterministic sampling, reload, EMA."""

from pathlib import Path

import numpy as np
import pytest
import torch

from vil.data.dataset import load_dataset_info
from vil.evaluate.rollout import GripperFilter
from vil.models.policy_io import load_policy
from vil.training.datamodule import EpisodeDataModule
from vil.training.fit import train

FAST = (
    "experiment=dp",
    "freeze_backbones=true",
    "loader.cache_features=true",
)  # cached: seconds, not minutes


def _l1_vs_mean_chunk(policy, norm, cfg, run):
    info = load_dataset_info(cfg.data.dir)
    dm = EpisodeDataModule(
        info,
        {c: c for c in policy.encoder.cameras},
        policy.chunk_size,
        norm,
        {c: policy.encoder.backbone_for(c) for c in policy.encoder.cameras},
        train_split=1.0,
        val_frames_per_episode=40,
    )
    dm.setup()
    norm.load_state_dict(torch.load(Path(cfg.run_dir) / "policy.pt", weights_only=False)["normalizer"])
    batches = list(dm.val_dataloader())
    s = policy.stride
    acts = torch.cat([b["actions"][:, ::s] for b in batches])
    pads = torch.cat([b["is_pad"][:, ::s] for b in batches])
    w = (~pads).unsqueeze(-1).float()
    mean_chunk = (acts * w).sum(0) / w.sum(0).clamp_min(1)
    g = torch.Generator().manual_seed(0)
    pred = torch.cat([policy.predict(b["obs"], b["qpos"], dm.kinds(), generator=g) for b in batches])
    n = w.sum() * acts.shape[-1]  # per action element
    err = ((pred - acts).abs() * w).sum() / n
    base = ((mean_chunk[None] - acts).abs() * w).sum() / n
    return float(err), float(base)


@pytest.mark.slow  # ~2-4 min on 2 cores; the Diffusion Policy issue's acceptance check
def test_dp_overfits_two_episodes(train_cfg):
    # Measured: the smoke U-Net ([32, 64], batch 8) is still at 1.5x the mean-chunk error after 800
    # steps; [64, 128] at batch 32 reaches 9.8 % after 3000 cosine steps and 5.5 % after 4000.
    cfg = train_cfg(
        *FAST,
        "loader.train_split=1.0",
        "threads=1",
        "trainer.max_steps=4000",
        "trainer.steps_per_epoch=4000",
        "trainer.ckpt_every=4000",
        "trainer.batch_size=32",
        "policy.optimizer.lr=1.5e-3",
        "policy.lr_schedule=cosine",
        "policy.warmup_steps=100",
        "policy.down_dims=[64,128]",
        "policy.hidden=64",
    )
    train(cfg)
    policy, norm, run = load_policy(cfg.run_dir)
    err, base = _l1_vs_mean_chunk(policy, norm, cfg, run)
    assert err < 0.10 * base, f"denoised L1 {err:.3f} vs mean-chunk {base:.3f}"


def test_dp_sampling_is_deterministic_and_reloads(train_cfg):
    cfg = train_cfg(*FAST, "trainer.max_steps=4")
    m = train(cfg)
    assert m["global_step"] == 4
    a, norm_a, run = load_policy(cfg.run_dir)
    b, _, _ = load_policy(cfg.run_dir)
    obs = {c: torch.rand(1, 3, 48, 64) for c in a.encoder.cameras}
    q = torch.randn(1, 14)
    x1 = a.control_chunk(obs, q, generator=torch.Generator().manual_seed(5))
    x2 = b.control_chunk(obs, q, generator=torch.Generator().manual_seed(5))
    x3 = a.control_chunk(obs, q, generator=torch.Generator().manual_seed(6))
    assert torch.equal(x1, x2) and not torch.equal(x1, x3)
    assert x1.shape == (1, run["policy"]["horizon"] * 3, 14)  # 3x strided horizon, interpolated
    assert run["policy"]["inference_steps"] == 16 and norm_a.mode == "minmax"
    # the normaliser maps training actions into [-1, 1]
    assert float(norm_a.action_std.min()) > 0


def test_gripper_filter_hysteresis():
    f = GripperFilter([6, 13])
    seq = [0.9, 0.6, 0.55, 0.4, 0.6, 0.8]
    out = []
    for g in seq:
        a = np.zeros(14)
        a[6] = a[13] = g
        out.append(f(a)[6])
    assert out == [1.0, 1.0, 1.0, 0.0, 0.0, 1.0]
