"""Robustness mechanism `augment`: random shifts and colour jitter on live, trainable image slots."""

from __future__ import annotations

import pytest
import torch

from vil.models.augment import ImageAugment


def test_shift_moves_content_by_at_most_the_pad_and_differs_per_sample():
    x = torch.zeros(16, 3, 24, 32)
    x[:, :, 10, 15] = 1.0  # one bright pixel
    g = torch.Generator().manual_seed(0)
    y = ImageAugment(shift_px=4)(x, generator=g)
    assert y.shape == x.shape
    pos = [torch.nonzero(y[i, 0] == 1.0)[0].tolist() for i in range(16)]
    for r, c in pos:
        assert abs(r - 10) <= 4 and abs(c - 15) <= 4
    assert len({tuple(p) for p in pos}) > 4  # a fresh offset per sample


def test_colour_jitter_stays_in_range_and_is_seeded():
    x = torch.rand(8, 3, 12, 16)
    aug = ImageAugment(color_jitter=0.2)
    a = aug(x, generator=torch.Generator().manual_seed(1))
    b = aug(x, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and not torch.equal(a, x)
    assert a.min() >= 0 and a.max() <= 1
    ratio = a.mean((1, 2, 3)) / x.mean((1, 2, 3))
    assert (ratio > 0.6).all() and (ratio < 1.5).all()  # bounded factors, not arbitrary noise
    with pytest.raises(ValueError, match="color_jitter < 1"):
        ImageAugment(color_jitter=1.5)


def test_augment_mechanism_trains_live_trainable_backbones(train_cfg, tmp_path):
    from omegaconf import OmegaConf

    from vil.training.fit import train

    m = train(train_cfg("mechanism=augment"))
    assert m["status"] == "done"
    run = tmp_path / "out" / "train" / "act+augment" / "transfer_cube" / "seed0"
    cfg = OmegaConf.load(run / "config.yaml")
    assert set(cfg.feature_kinds.values()) == {"image"}  # no cached features under augmentation
    assert cfg.mechanism.name == "augment" and cfg.encoder_resolved.exocentric.freeze is False


def test_pretrain_writes_weights_the_backbone_loads_and_the_mechanism_uses(tmp_path, compose_cfg):
    """Plumbing of `python -m vil.pretrain` at a tiny size (the quality is an experiment's question)."""
    from vil.models.backbones import build_backbone
    from vil.models.policy_io import encoder_config
    from vil.training.trunk_pretraining import pretrain, random_views

    out = tmp_path / "xview.pt"
    cfg = compose_cfg("pretrain", f"out={out}", "render.episodes=1", "render.every=100", "pretrain.steps=2",
                      "pretrain.batch=4", "progress=false", preset=None, root=None)  # fmt: skip
    meta = pretrain(cfg)
    assert out.is_file() and meta["renders"]["states"] == 4 and len(meta["losses"]) == 2
    bb = build_backbone("resnet18", str(out))
    sd = torch.load(out, weights_only=True)
    assert torch.allclose(bb.trunk[4][0].conv1.weight, sd["layer1.0.conv1.weight"])  # loaded, not random
    # every rendered camera keeps >= 15 deg from the test views
    from vil.data.multiview import check_separation

    seps = check_separation(
        {c["name"] + str(i): c for i, c in enumerate(meta["renders"]["cameras"])}, ["symmetric", "novel"]
    )
    assert min(min(v.values()) for v in seps.values()) >= 15
    with pytest.raises(ValueError, match="cannot sample"):
        import numpy as np

        random_views(np.random.default_rng(0), 3, {"azimuth": [80, 100], "elevation": [40, 50], "distance": [0.8, 0.9],
                     "target_jitter": [0, 0, 0]}, ["symmetric"], 60.0)  # fmt: skip
    tcfg = compose_cfg("train", "experiment=act", "mechanism=pretrain", f"pretrain_weights={out}")
    enc = encoder_config(tcfg)
    assert (
        enc["shared"] is False
        and enc["exocentric"]["weights"] == str(out)
        and enc["exocentric"]["freeze"] is True
    )


def test_interrupted_pretraining_resumes_to_the_uninterrupted_weights(tmp_path, monkeypatch, compose_cfg):
    """A crash mid-run loses at most `checkpoint_every` steps: the rerun reuses the renders, continues
    from the checkpoint and ends with the weights of a run that was never interrupted."""
    import vil.training.trunk_pretraining as vp

    def cfg(out, *extra):
        return compose_cfg("pretrain", f"out={out}", "render.episodes=1", "render.every=100", "pretrain.steps=4",
                           "pretrain.batch=4", "pretrain.checkpoint_every=2", "progress=false", "threads=1",
                           *extra, preset=None, root=None)  # fmt: skip

    whole = vp.pretrain(cfg(tmp_path / "whole.pt"))
    out = tmp_path / "cut.pt"
    real, calls = vp.nt_xent, []

    def crash_at_step_3(*a, **k):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(vp, "nt_xent", crash_at_step_3)
    with pytest.raises(KeyboardInterrupt):
        vp.pretrain(cfg(out))
    ckpt, renders = vp._work_files(out)
    assert not out.exists() and ckpt.is_file() and renders.is_file()
    assert torch.load(ckpt, weights_only=False)["step"] == 2
    monkeypatch.setattr(vp, "nt_xent", real)
    # other settings are refused, naming what differs, and the resume state is kept
    with pytest.raises(ValueError, match=r"different \['pretrain'\]"):
        vp.pretrain(cfg(out, "pretrain.lr=0.01"))
    monkeypatch.setattr(vp, "render_pairs", lambda *a, **k: pytest.fail("renders were not reused"))
    cut = vp.pretrain(cfg(out))
    assert cut["resumed_at_step"] == 2 and cut["losses"] == pytest.approx(whole["losses"], abs=1e-6)
    a, b = torch.load(tmp_path / "whole.pt", weights_only=True), torch.load(out, weights_only=True)
    assert a.keys() == b.keys() and all(torch.allclose(a[k].float(), b[k].float(), atol=1e-6) for k in a)
    assert not ckpt.exists() and not renders.exists()  # cleaned up once the weights are written


def test_per_view_appearance_gives_each_camera_of_a_state_its_own_lighting_and_table_colour():
    """`render.appearance=view` removes the shortcut `experiments/robustness/invariance.py` found
    (positives matched through the lighting / table colour their two cameras shared): with one fixed
    camera, a state's two renders are identical per state and differ per view; a bad value is refused."""
    import numpy as np
    from omegaconf import OmegaConf

    from vil.core.config import CONF_DIR
    from vil.training.trunk_pretraining import render_pairs

    r = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "pretrain.yaml").render, resolve=True)
    fixed_camera = {"azimuth": [-20, -20], "elevation": [45, 45], "distance": [0.9, 0.9],
                    "target_jitter": [0, 0, 0], "roll": 0, "fovy": 78}  # fmt: skip
    r.update(seed=0, episodes=1, every=200, height=48, width=64, cameras=fixed_camera)
    per_state, _ = render_pairs({**r, "appearance": "state"}, progress=False)
    per_view, _ = render_pairs({**r, "appearance": "view"}, progress=False)
    assert per_state.shape == per_view.shape == (2, 2, 48, 64, 3)
    gap = lambda x: np.abs(x[:, 0].astype(int) - x[:, 1].astype(int)).mean((1, 2, 3))  # noqa: E731
    assert gap(per_state).max() == 0  # same camera, same lighting: the same image
    assert gap(per_view).min() > 2.0  # same camera, own lighting and table colour: visibly different
    with pytest.raises(ValueError, match=r"render.appearance='camera'.*state, view"):
        render_pairs({**r, "appearance": "camera"}, progress=False)
