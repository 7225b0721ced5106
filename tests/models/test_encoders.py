import pytest
import torch

from vil.core.config import group_options, to_dict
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


def test_feature_ablation_removes_exactly_the_ablated_camera():
    cfg = {"name": "resnet18", "egocentric": {"name": "resnet18"}, "exocentric": {"name": "resnet18"}}
    enc = build_encoder(cfg, ["wrist"], "left", hidden=32).eval()
    bb = enc.backbone_for("left")
    with torch.no_grad():  # a fitted, non-trivial training mean (as vil.train leaves it)
        raw = bb.trunk_forward(torch.rand(8, 3, 48, 64))
        enc.stats["left"].set(raw.mean((0, 2, 3)) + 0.5, raw.std((0, 2, 3)).clamp_min(1e-3))
    wrist = torch.rand(1, 3, 48, 64)
    a, b = ({"wrist": wrist, "left": torch.rand(1, 3, 48, 64)} for _ in range(2))
    with torch.no_grad():
        assert not torch.allclose(enc(a)[0], enc(b)[0])  # the exocentric image matters
        assert enc.set_ablation(["exocentric"]) == ["left"]
        ta, tb = enc(a)[0], enc(b)[0]
        torch.testing.assert_close(ta, tb)  # ... and no longer does
        n_wrist = bb.output_hw(48, 64)[0] * bb.output_hw(48, 64)[1]
        wrist_only = {"wrist": wrist, "left": a["left"]}
        enc.set_ablation([])
        t_full = enc(wrist_only)[0]
        # the wrist tokens are untouched; the exocentric ones are the mean image's tokens, constant in space
        torch.testing.assert_close(ta[:, :n_wrist], t_full[:, :n_wrist])
        assert not torch.allclose(ta[:, n_wrist:], t_full[:, n_wrist:])
        assert torch.allclose(ta[:, n_wrist:], ta[:, n_wrist:][:, :1].expand_as(ta[:, n_wrist:]))
    with pytest.raises(ValueError, match=r"cannot ablate camera 'top'.*\['wrist', 'left'\]"):
        enc.set_ablation(["top"])
    trainable = build_encoder(
        {
            "name": "t",
            "egocentric": {"name": "resnet18", "freeze": False},
            "exocentric": {"name": "resnet18"},
        },
        ["wrist"],
        "left",
        hidden=32,
    )
    with pytest.raises(ValueError, match="'wrist': its backbone is trainable"):
        trainable.set_ablation(["wrist"])
