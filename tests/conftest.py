"""Shared fixtures: real configs composed with the smoke preset, temporary data/output folders."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from hydra.core.global_hydra import GlobalHydra  # noqa: E402

from vil.config import CONF_DIR  # noqa: E402


@pytest.fixture
def compose_cfg(tmp_path: Path):
    """compose_cfg(config_name, *overrides) -> DictConfig, with paths under tmp_path (the smoke
    preset unless the overrides name another)."""

    def _compose(config_name: str = "collect", *overrides: str):
        preset = [] if any(o.startswith("preset=") for o in overrides) else ["preset=smoke"]
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(
                config_name=config_name,
                overrides=[f"paths.root_dir={tmp_path}", *preset, *overrides],
            )

    yield _compose
    GlobalHydra.instance().clear()


@pytest.fixture(scope="session")
def smoke_data_root(tmp_path_factory) -> Path:
    """Two scripted cube episodes at the smoke size (48x64), recorded once per test session."""
    from vil.collect import run_collect

    root = tmp_path_factory.mktemp("vilroot")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="collect", overrides=[f"paths.root_dir={root}", "preset=smoke"])
    GlobalHydra.instance().clear()
    run_collect(cfg)
    return root


@pytest.fixture
def train_cfg(smoke_data_root, tmp_path):
    """train_cfg(*overrides) -> DictConfig of vil.train on the smoke dataset, outputs under tmp_path."""

    def _compose(*overrides: str):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(
                config_name="train",
                overrides=[
                    f"paths.root_dir={smoke_data_root}",
                    f"paths.output_dir={tmp_path}/out",
                    "preset=smoke",
                    *overrides,
                ],
            )

    yield _compose
    GlobalHydra.instance().clear()


@pytest.fixture
def one_thread():
    """torch at one thread for the test (timing-independent kernels, and fair to a busy machine)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
