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

    from vil.train import train

    m = train(train_cfg("mechanism=augment"))
    assert m["status"] == "done"
    run = tmp_path / "out" / "train" / "act+augment" / "transfer_cube" / "seed0"
    cfg = OmegaConf.load(run / "config.yaml")
    assert set(cfg.feature_kinds.values()) == {"image"}  # no cached features under augmentation
    assert cfg.mechanism.name == "augment" and cfg.encoder_resolved.exocentric.freeze is False
