"""The fine-tuned pretrained overlay really trains its exocentric trunk, at its own learning rate,
under a preset that freezes every other backbone; the frozen overlays keep theirs fixed."""

from __future__ import annotations

from vil.core.config import to_dict
from vil.models.policy_io import build_policy, encoder_config


def test_finetune_overlay_trains_the_exocentric_trunk_at_its_own_lr(train_cfg):
    from vil.models.lit import param_groups

    cfg = train_cfg("experiment=vil_effnet_imagenet_ft", "freeze_backbones=true")
    enc = encoder_config(cfg)
    assert enc["exocentric"]["freeze"] is False and enc["egocentric"]["freeze"] is True
    policy, _ = build_policy({**to_dict(cfg), "encoder_resolved": enc}, 14, 14)
    exo = policy.encoder.backbone_for(policy.encoder.exocentric)
    assert not exo.freeze and all(p.requires_grad for p in exo.trunk.parameters())
    groups = {g["name"]: g for g in param_groups(policy, 2e-4, 2e-4)}
    trunk = groups["trunk@1e-05"]
    assert trunk["lr"] == 1e-5 and sum(p.numel() for p in trunk["params"]) == sum(
        p.numel() for p in exo.trunk.parameters()
    )
    # the wrist trunks stay frozen: only their adapters train, at lr_backbone
    wrist = policy.encoder.backbone_for(policy.encoder.cameras[0])
    assert wrist.freeze and not any(p.requires_grad for p in wrist.trunk.parameters())


def test_frozen_pretrained_overlays_keep_every_trunk_frozen(train_cfg):
    for exp in ("vil_effnet_imagenet", "vil_effnet_random", "all_effnet_imagenet"):
        enc = encoder_config(train_cfg(f"experiment={exp}", "freeze_backbones=true"))
        assert enc["exocentric"]["freeze"] and enc["egocentric"]["freeze"], exp
    enc = encoder_config(train_cfg("experiment=all_effnet_imagenet"))
    assert enc["egocentric"]["name"] == enc["exocentric"]["name"] == "effnet_lite0"
    assert enc["egocentric"]["weights"] == "imagenet"
