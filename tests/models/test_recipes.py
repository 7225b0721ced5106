"""Training recipes (conf/recipe/): LeRobot's ACT budget, trained trunks at their own lr, and the
parity recipe's ACT options (init, decoder norm, L1 reduction, gradient clipping), composed and trained."""

import json
from pathlib import Path

import pytest
import torch

from vil.models.lit import param_groups
from vil.models.policy_io import build_policy, load_policy
from vil.training.fit import train
from vil.training.runs import resolve_run


def _built(train_cfg, *overrides):
    cfg = train_cfg(*overrides)
    resolved, info, _ = resolve_run(cfg)
    policy, _ = build_policy(resolved, info.state_dim, info.action_dim)
    return cfg, resolved, policy


@pytest.mark.parametrize("experiment", ["act", "dp"])
def test_lerobot_budget_is_act_s_reference_budget_and_dp_keeps_its_own(compose_cfg, experiment):
    cfg = compose_cfg("train", f"experiment={experiment}", "preset=quick", "train_recipe=lerobot_budget")
    tr, p = cfg.trainer, cfg.policy
    got = (tr.batch_size, tr.max_steps, p.optimizer.lr, p.lr_schedule, p.warmup_steps)
    assert got == (
        (8, 3000, 1e-4, "constant", 0) if experiment == "act" else (32, 10000, 1e-3, "cosine", 100)
    )
    assert cfg.run_dir.endswith(f"{cfg.experiment_name}_lerobot_budget/transfer_cube/seed0")


def test_the_trained_recipe_trains_every_trunk_at_its_own_lr(train_cfg):
    _, resolved, policy = _built(train_cfg, "experiment=vil", "train_recipe=trained")
    assert all(not b["freeze"] and b["lr"] == 1e-5 for b in
               (resolved["encoder_resolved"]["egocentric"], resolved["encoder_resolved"]["exocentric"]))  # fmt: skip
    groups = {g["name"]: g for g in param_groups(policy, 1e-4, 1e-4)}
    trunk = {id(p) for bb in policy.encoder.backbones.values() for p in bb.trunk.parameters()}
    assert {id(p) for p in groups["trunk@1e-05"]["params"]} == trunk and groups["trunk@1e-05"]["lr"] == 1e-5
    assert groups["policy"]["lr"] == 1e-4


def test_the_lerobot_act_recipe_sets_each_option_and_trains(train_cfg):
    cfg, resolved, policy = _built(train_cfg, "experiment=act", "train_recipe=lerobot_act", "trainer.max_steps=3",
                                   "trainer.ckpt_every=3", "trainer.steps_per_epoch=3")  # fmt: skip
    assert cfg.loader.train_split == 1.0 and cfg.trainer.gradient_clip_val == 10.0
    assert policy.encoder.feature_stats == "none" and len(policy.vae_layers) == 4
    assert isinstance(policy.dec_norm, torch.nn.LayerNorm) and policy.l1_reduction == "all"
    assert (
        0.8 < float(policy.query.detach().std()) < 1.2
    )  # N(0, 1) learned embeddings (LeRobot's nn.Embedding)
    w = policy.enc_layers[0].ff[0].weight  # Xavier-uniform: bound sqrt(6 / (fan_in + fan_out))
    bound = (6 / (w.shape[0] + w.shape[1])) ** 0.5
    assert float(w.abs().max()) <= bound and float(w.abs().max()) > 0.9 * bound
    m = train(cfg)
    assert m["status"] == "done" and m["global_step"] == 3
    loaded, _, run = load_policy(cfg.run_dir)
    assert isinstance(loaded.dec_norm, torch.nn.LayerNorm) and run["recipe"] == m["recipe"]
    assert (
        json.loads((Path(cfg.run_dir) / "metrics.json").read_text())["config_fingerprint"]
        == resolved["config_fingerprint"]
    )


def test_l1_over_every_entry_weighs_a_padded_chunk_by_its_valid_share(train_cfg):
    _, _, policy = _built(train_cfg, "experiment=act", "freeze_backbones=true")
    policy.eval()
    torch.manual_seed(0)
    K, A = policy.chunk_size, policy.action_dim
    is_pad = torch.zeros(2, K, dtype=torch.bool)
    is_pad[:, K // 4 :] = True  # a quarter of each chunk is real
    obs = {c: torch.rand(2, 3, 48, 64) for c in policy.encoder.cameras}
    batch = {"qpos": torch.randn(2, 14), "actions": torch.randn(2, K, A), "is_pad": is_pad, "obs": obs}
    losses = {}
    for mode in ("valid", "all"):
        policy.l1_reduction = mode
        torch.manual_seed(1)  # the same latent sample
        losses[mode] = float(policy(batch)["l1"])
    assert losses["all"] == pytest.approx(losses["valid"] * (K // 4) / K, rel=1e-5)
