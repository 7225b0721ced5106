import functools

import pytest
import torch
from torch import nn

from vil.models.lit import LitPolicy, param_groups


class _Toy(nn.Module):
    def __init__(self):
        super().__init__()
        self.head = nn.Linear(2, 2)
        self.encoder = nn.Module()
        self.encoder.backbones = nn.ModuleDict({"wrist": nn.Linear(2, 2)})


def _lit(**kw):
    opt = functools.partial(torch.optim.AdamW, lr=1e-3)
    return LitPolicy(_Toy(), nn.Identity(), opt, 1e-5, {}, **kw)


def test_param_groups_split_backbone_and_rest():
    groups = {g["name"]: g for g in param_groups(_Toy(), 1e-3, 1e-5)}
    assert groups["backbone"]["lr"] == 1e-5 and len(groups["backbone"]["params"]) == 2
    assert groups["policy"]["lr"] == 1e-3 and len(groups["policy"]["params"]) == 2


def test_cosine_schedule_warms_up_then_decays_to_zero():
    lit = _lit(warmup_steps=10, lr_schedule="cosine", total_steps=110)
    assert lit.lr_factor(0) == pytest.approx(0.1) and lit.lr_factor(9) == pytest.approx(1.0)
    assert lit.lr_factor(60) == pytest.approx(0.5) and lit.lr_factor(110) == pytest.approx(0.0, abs=1e-12)
    const = _lit(warmup_steps=10)
    assert const.lr_factor(500) == 1.0
    with pytest.raises(ValueError, match="valid: \\['constant', 'cosine'\\]"):
        _lit(lr_schedule="step")
