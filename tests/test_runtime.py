"""The precision rule over every kind of machine this project meets, and its record in a run."""

from __future__ import annotations

import json

import pytest
from omegaconf import OmegaConf

from vil.core.runtime import DeviceCaps, device_caps, resolve_precision

AVX2 = frozenset({"sse4_2", "avx", "avx2", "fma"})
AVX512 = AVX2 | {"avx512f", "avx512bw", "avx512vl", "avx512_vnni"}


@pytest.mark.parametrize(
    "caps, want",
    [
        (DeviceCaps("cpu", cpu_capability="AVX2", cpu_flags=AVX2), "32-true"),
        (DeviceCaps("cpu", cpu_capability="AVX512", cpu_flags=AVX512), "32-true"),  # no bf16 dot products
        (DeviceCaps("cpu", cpu_capability="AVX512", cpu_flags=AVX512 | {"avx512_bf16"}), "bf16-mixed"),
        (
            DeviceCaps("cpu", cpu_capability="AVX512", cpu_flags=AVX512 | {"amx_tile", "amx_bf16"}),
            "bf16-mixed",
        ),
        (DeviceCaps("cpu", cpu_capability="DEFAULT", cpu_flags=frozenset({"neon", "asimd"})), "32-true"),
        (DeviceCaps("cpu"), "32-true"),  # no flag list (not Linux): no native-bf16 claim
        (DeviceCaps("cuda", name="A100", cuda_bf16=True), "bf16-mixed"),
        (DeviceCaps("cuda", name="V100", cuda_bf16=False), "16-mixed"),
        (DeviceCaps("mps"), "32-true"),
    ],
    ids=["avx2", "avx512", "avx512_bf16", "amx", "arm", "unknown-cpu", "cuda-bf16", "cuda-fp16", "mps"],
)
def test_auto_precision_follows_the_hardware(caps, want):
    got, reason = resolve_precision("auto", caps)
    assert got == want
    assert reason.startswith("auto:") and caps.kind in reason


@pytest.mark.parametrize("explicit", ["bf16-mixed", "32-true", "16-mixed"])
def test_an_explicit_precision_wins_on_every_machine(explicit):
    for caps in (DeviceCaps("cpu", cpu_flags=AVX2), DeviceCaps("cpu", cpu_flags=AVX512 | {"amx_bf16"})):
        assert resolve_precision(explicit, caps) == (explicit, f"set explicitly to {explicit}")


def test_unknown_precision_names_the_valid_ones():
    with pytest.raises(
        ValueError, match=r"trainer.precision='bf16'; valid: \['auto', '32-true', 'bf16-mixed'"
    ):
        resolve_precision("bf16", DeviceCaps("cpu"))


def test_this_machine_is_read_consistently():
    import torch

    caps = device_caps("cpu")
    assert caps.kind == "cpu" and caps.cpu_capability == torch.backends.cpu.get_cpu_capability()
    want = "bf16-mixed" if {"avx512_bf16", "amx_bf16"} & caps.cpu_flags else "32-true"
    assert resolve_precision("auto", caps)[0] == want


@pytest.mark.parametrize("preset", ["smoke", "quick", "paper"])
def test_every_preset_defaults_to_auto(compose_cfg, preset):
    assert compose_cfg("train", f"preset={preset}").trainer.precision == "auto"


def test_a_run_records_the_precision_it_used(train_cfg):
    from vil.training.fit import train

    cfg = train_cfg("experiment=act", "trainer.max_steps=2", "trainer.ckpt_every=2", "threads=1")
    m = train(cfg)
    want, reason = resolve_precision("auto", device_caps("cpu"))
    assert m["precision"] == want and m["precision_reason"] == reason
    run = OmegaConf.load(f"{cfg.run_dir}/config.yaml")
    assert run.trainer.precision == want and run.runtime.precision_requested == "auto"
    assert json.loads(open(f"{cfg.run_dir}/metrics.json").read())["device"]["cpu_capability"]


@pytest.mark.slow  # inductor compiles the policy on the CPU: minutes
def test_compiled_training_keeps_the_policy_file_loadable(train_cfg):
    """`trainer.compile=true` compiles the policy in place: the run's files hold the same parameter
    names as an uncompiled run, so evaluation loads them without torch.compile."""
    from vil.models.policy_io import load_policy
    from vil.training.fit import train

    base = ("experiment=act", "trainer.max_steps=2", "trainer.ckpt_every=2", "threads=1")
    plain = train_cfg(*base)
    compiled = train_cfg(*base, "trainer.compile=true", "run_dir=${paths.output_dir}/compiled")
    assert train(compiled)["status"] == "done" and train(plain)["status"] == "done"
    a, _, _ = load_policy(plain.run_dir)
    b, _, _ = load_policy(compiled.run_dir)
    assert list(a.state_dict()) == list(b.state_dict())


def test_git_state_names_the_checkout_commit():
    import subprocess
    from pathlib import Path

    from vil.core.runtime import git_state, provenance

    repo = Path(__file__).resolve().parents[1]
    if not (repo / ".git").exists():
        pytest.skip("not a git checkout")
    git_state.cache_clear()  # read once per process: a commit made while the suite runs would be missed
    head = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout
    state = git_state()
    assert state["commit"] == head.strip() and isinstance(state["dirty"], bool)
    assert provenance()["git"] == state
