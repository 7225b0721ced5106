"""Checks that need a CUDA device (`pytest -m gpu`, run by `make gpu-check`; skipped elsewhere)."""

from __future__ import annotations

import pytest
import torch

pytestmark = [
    pytest.mark.gpu,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device"),
]


def test_auto_precision_on_this_gpu():
    from vil.core.runtime import device_caps, resolve_precision

    caps = device_caps("cuda")
    assert caps.kind == "cuda" and caps.name
    want = "bf16-mixed" if torch.cuda.is_bf16_supported() else "16-mixed"
    assert resolve_precision("auto", caps)[0] == want


@pytest.mark.parametrize("experiment", ["act", "dp"])
def test_training_on_the_gpu_and_loading_anywhere(train_cfg, experiment):
    """A smoke run on the GPU (DP: its EMA copies live on the GPU beside the weights, else diffusers'
    EMA step mixes devices) loads onto the CPU and onto the GPU with equal outputs."""
    from vil.models.policy_io import load_policy
    from vil.training.fit import train

    cfg = train_cfg(f"experiment={experiment}", "trainer.accelerator=gpu", "trainer.max_steps=6",
                    "trainer.ckpt_every=3", "trainer.steps_per_epoch=3")  # fmt: skip
    m = train(cfg)
    assert m["status"] == "done" and m["global_step"] == 6 and m["device"]["kind"] == "cuda"
    cpu, norm_c, _ = load_policy(cfg.run_dir)
    gpu, norm_g, _ = load_policy(cfg.run_dir, device="cuda")
    assert next(gpu.parameters()).device.type == "cuda"
    for (k, a), b in zip(cpu.state_dict().items(), gpu.state_dict().values(), strict=True):
        assert torch.equal(a, b.cpu()), k
    assert all(torch.isfinite(v).all() for v in cpu.state_dict().values() if v.is_floating_point())
