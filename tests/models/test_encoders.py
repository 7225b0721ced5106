import pytest
import torch

from vil.config import group_options, to_dict
from vil.models.encoder import build_encoder

CAMS = {"transfer_cube": ["wrist"], "insertion": ["wrist", "wrist2"]}


@pytest.mark.parametrize("option", group_options("encoder"))
@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_encoder_options_build_and_run(train_cfg, option, task):
    cfg = train_cfg("experiment=vil", f"encoder={option}", f"task={task}")
    enc_cfg = to_dict(cfg.encoder)
    enc = build_encoder(enc_cfg, CAMS[task], "left", hidden=32)
    expect = CAMS[task] + ([] if option == "ego_only" else ["left"])
    assert enc.cameras == expect
    x = {c: torch.rand(2, 3, 48, 64) for c in enc.cameras}
    tokens, pos = enc(x)
    per_cam = {"vit_s": 49}
    n = sum(per_cam.get(enc.backbone_for(c).name, 4) for c in enc.cameras)
    assert tokens.shape == (2, n, 32) and pos.shape == (n, 32)
    assert enc.pooled(x).shape == (2, 32 * len(enc.cameras))
    # which parameters train: adapters and the shared projection, never a frozen trunk
    for c in enc.cameras:
        bb = enc.backbone_for(c)
        assert all(p.requires_grad != bb.freeze for p in bb.trunk.parameters())
    if option == "shared_resnet18":
        assert len(enc.backbones) == 1
    else:
        assert len(enc.backbones) == len(enc.cameras)
    if option == "hybrid":
        assert enc.backbone_for("wrist").name == "resnet18" and enc.backbone_for("left").name == "swin_t"


def test_mapping_that_does_not_match_the_cameras_fails_clearly():
    cfg = {"name": "hybrid", "egocentric": {"name": "resnet18"}, "exocentric": {"name": "swin_t"}}
    with pytest.raises(ValueError, match="needs an exocentric camera but the dataset has none"):
        build_encoder(cfg, ["wrist"], None, 32)
    bad = {"name": "x", "shared": True, "egocentric": {"name": "resnet18"}, "exocentric": {"name": "swin_t"}}
    with pytest.raises(ValueError, match="shared=true needs one backbone"):
        build_encoder(bad, ["wrist"], "left", 32)
