"""Per-camera trunk-feature statistics with a shared trunk, and feature ablation with each camera's own
training mean (issue: 'two shared-trunk defects'). Both tests failed before the fix: the shared trunk's
statistics were fitted once, from the first (wrist) slot, and applied to every camera; the ablated
exocentric slot received the standardised *wrist* mean."""

import pytest
import torch

from vil.models.policy_io import build_policy
from vil.training.fit import _data_module
from vil.training.runs import resolve_run

_BUILT: dict[
    tuple[str, ...], tuple
] = {}  # overrides -> (policy, data module): read-only, built once a process


def _policy_and_data(train_cfg, *overrides):
    """What vil.train builds before fitting: the policy, and its data module after `setup` (the feature
    statistics fitted), frozen trunks with cached features, every training frame in the statistics."""
    if overrides not in _BUILT:
        _BUILT[overrides] = _build(train_cfg, *overrides)
    return _BUILT[overrides]


def _build(train_cfg, *overrides):
    cfg = train_cfg(
        "experiment=act", "freeze_backbones=true", "loader.feature_stat_frames=100000", *overrides
    )
    resolved, info, caps = resolve_run(cfg)
    policy, norm = build_policy(resolved, info.state_dim, info.action_dim)
    dm = _data_module(cfg, info, policy, norm, caps)
    dm.setup("fit")
    return policy.eval(), dm


def _training_features(dm, n: int = 256) -> dict[str, torch.Tensor]:
    """Cached raw trunk features of `n` training frames per slot (the same frames for every slot)."""
    rows = torch.randperm(len(dm.train_store.rows), generator=torch.Generator().manual_seed(1))[:n]
    views = torch.zeros_like(rows)
    return {s: dm.train_store.frames[s].read(rows, views).float() for s in dm.slots}


def _camera_tokens(policy, feats: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """{camera: (B, tokens, hidden)} from trunk features, split in the encoder's camera order."""
    enc = policy.encoder
    with torch.no_grad():
        tokens, _ = enc(feats, "trunk")
    out, i = {}, 0
    for cam in enc.cameras:
        n = feats[cam].shape[-2] * feats[cam].shape[-1]
        out[cam], i = tokens[:, i : i + n], i + n
    return out


def test_a_shared_trunk_standardises_each_camera_with_its_own_statistics(train_cfg):
    policy, dm = _policy_and_data(train_cfg)
    enc = policy.encoder
    assert enc.shared and len(enc.cameras) == 2  # one trunk for the wrist and the exocentric camera
    bias = enc.proj.bias.detach()
    for cam, tok in _camera_tokens(policy, _training_features(dm)).items():
        # the 1x1 projection is affine: training features of mean zero give a mean token equal to its bias
        centred = tok - bias
        offset = centred.mean((0, 1)).norm() / centred.norm(dim=-1).mean()
        assert offset < 0.25, (
            f"camera {cam!r}: its standardised training features are off-centre ({offset:.2f})"
        )


def test_pooled_statistics_are_shared_by_the_cameras_of_one_trunk(train_cfg):
    policy, _ = _policy_and_data(train_cfg, "encoder.feature_stats=pooled")
    (a, b) = (policy.encoder.stats[c] for c in policy.encoder.cameras)
    assert torch.equal(a.mean, b.mean) and torch.equal(a.std, b.std) and bool(a.fitted) and bool(b.fitted)
    slot, _ = _policy_and_data(train_cfg)
    (c, d) = (slot.encoder.stats[x] for x in slot.encoder.cameras)
    assert not torch.allclose(c.mean, d.mean)  # the cameras' features differ: per-slot statistics differ
    # pooled = over both cameras' frames, equally many of each: between the two per-slot means
    assert torch.allclose(a.mean, (c.mean + d.mean) / 2, rtol=1e-4, atol=1e-4 * float(c.mean.abs().max()))


def test_ablating_a_camera_of_a_shared_trunk_gives_that_cameras_own_training_mean(train_cfg):
    policy, dm = _policy_and_data(train_cfg)
    enc = policy.encoder
    exo = enc.exocentric
    every = {s: dm.train_store.frames[s].read(torch.arange(len(dm.train_store.rows)), None) for s in dm.slots}
    mean_tok = _camera_tokens(policy, {s: f.float() for s, f in every.items()})[exo].mean((0, 1))
    feats = _training_features(dm, 4)
    assert enc.set_ablation(["exocentric"]) == [exo]
    try:
        ablated = _camera_tokens(policy, feats)
    finally:
        enc.set_ablation([])
    # the ablated slot carries the exocentric camera's training-mean token (constant over frames and
    # positions); the wrist tokens are untouched
    scale = float(mean_tok.norm())
    assert torch.allclose(ablated[exo], mean_tok.expand_as(ablated[exo]), atol=1e-3 * scale, rtol=1e-3)
    plain = _camera_tokens(policy, feats)
    wrist = enc.cameras[0]
    torch.testing.assert_close(ablated[wrist], plain[wrist])


@pytest.mark.parametrize("mode", ["slot", "pooled", "none"])
def test_every_mode_keeps_each_cameras_training_mean_for_ablation(train_cfg, mode):
    policy, dm = _policy_and_data(train_cfg, *([] if mode == "slot" else [f"encoder.feature_stats={mode}"]))
    st = {c: policy.encoder.stats[c] for c in policy.encoder.cameras}
    assert all(bool(s.fitted) for s in st.values())
    # `none` passes the raw features through (LeRobot's ACT has no such standardisation)
    x = torch.randn(2, st[policy.encoder.exocentric].mean.numel(), 2, 2)
    same = torch.equal(st[policy.encoder.exocentric](x), x)
    assert same == (mode == "none")


def test_a_policy_saved_before_per_slot_statistics_loads_and_computes_what_it_trained_with():
    """A shared-trunk state dict of the old layout (`backbones.shared.feat_mean/std`, the wrist camera's)
    loads strictly: both cameras standardised with those numbers, as in training; ablating the
    exocentric camera is refused (the file holds no training mean of its own)."""
    from vil.models.encoder import build_encoder

    cfg = {"name": "shared_resnet18", "shared": True, "egocentric": {"name": "resnet18"},
           "exocentric": {"name": "resnet18"}}  # fmt: skip
    enc = build_encoder(cfg, ["wrist"], "left", hidden=16).eval()
    mean, std = torch.randn(512), torch.rand(512) + 0.5
    old = {k: v for k, v in enc.state_dict().items() if not k.startswith("stats.")}
    old |= {"backbones.shared.feat_mean": mean, "backbones.shared.feat_std": std}
    loaded = build_encoder(cfg, ["wrist"], "left", hidden=16).eval()
    loaded.load_state_dict(old)  # strict
    for cam, own in (("wrist", True), ("left", False)):
        st = loaded.stats[cam]
        assert torch.equal(st.mean, mean) and torch.equal(st.std, std) and bool(st.fitted) == own
    feats = {c: torch.randn(2, 512, 2, 2) for c in ("wrist", "left")}
    with torch.no_grad():
        got, _ = loaded(feats, "trunk")
        want = torch.cat([loaded.proj((f - mean[None, :, None, None]) / std[None, :, None, None])
                          .flatten(2).transpose(1, 2) for f in feats.values()], 1)  # fmt: skip
    torch.testing.assert_close(got, want)
    with pytest.raises(ValueError, match="saved before per-camera feature statistics"):
        loaded.set_ablation(["exocentric"])
    assert loaded.set_ablation(["wrist"]) == ["wrist"]
