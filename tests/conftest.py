"""Shared fixtures: real configs composed with the smoke preset, temporary data/output folders."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
if os.environ.get("PYTEST_XDIST_WORKER_COUNT"):  # `make test` runs pytest processes side by side:
    # each gets its share of the cores for torch (the configs' `threads` reads VIL_THREADS), in this
    # process and the CLI runs it starts; oversubscribed OpenMP threads made training tests 2-6x slower
    _share = str(max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"])))
    os.environ.setdefault("VIL_THREADS", _share)
    os.environ.setdefault("OMP_NUM_THREADS", _share)

from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from hydra.core.global_hydra import GlobalHydra  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from vil.core.config import CONF_DIR  # noqa: E402


def compose_config(
    config_name: str | None, overrides: Sequence[str] = (), *, return_hydra_config: bool = False
) -> DictConfig:
    """A root config of conf/ composed by Hydra with exactly `overrides` (nothing added): the one place
    in tests/ that initialises Hydra. Usable outside fixtures (module- and session-scoped setup, helpers
    of a test file: `from tests.conftest import compose_config`). Any Hydra left initialised by earlier
    code is cleared first, and Hydra is left cleared afterwards."""
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(
                config_name=config_name, overrides=list(overrides), return_hydra_config=return_hydra_config
            )
    finally:
        GlobalHydra.instance().clear()


@pytest.fixture
def compose_cfg(tmp_path: Path):
    """compose_cfg(config_name, *overrides, preset="smoke", root=tmp_path) -> DictConfig, with
    `paths.root_dir=<root>` and `preset=<preset>` before the overrides. `preset=None` (or an override
    naming `preset=`) adds no preset (eval, pretrain and calibrate have no preset group); `root=None`
    adds no `paths.root_dir` (the config's own)."""

    def _compose(
        config_name: str = "collect",
        *overrides: str,
        preset: str | None = "smoke",
        root: Path | str | None = tmp_path,
    ) -> DictConfig:
        if any(o.startswith("preset=") for o in overrides):
            preset = None
        extra = [f"paths.root_dir={root}"] if root is not None else []
        extra += [f"preset={preset}"] if preset is not None else []
        return compose_config(config_name, [*extra, *overrides])

    yield _compose
    GlobalHydra.instance().clear()  # whatever the test itself initialised


@pytest.fixture(scope="session")
def smoke_data_root(tmp_path_factory) -> Path:
    """Two scripted cube episodes at the smoke size (48x64), recorded once per test session."""
    from vil.data.demos import run_collect

    root = tmp_path_factory.mktemp("vilroot")
    run_collect(compose_config("collect", [f"paths.root_dir={root}", "preset=smoke"]))
    return root


@pytest.fixture
def train_cfg(smoke_data_root, tmp_path):
    """train_cfg(*overrides) -> DictConfig of vil.train on the smoke dataset, outputs under tmp_path."""

    def _compose(*overrides: str) -> DictConfig:
        return compose_config(
            "train",
            [
                f"paths.root_dir={smoke_data_root}",
                f"paths.output_dir={tmp_path}/out",
                "preset=smoke",
                *overrides,
            ],
        )

    yield _compose
    GlobalHydra.instance().clear()  # whatever the test itself initialised


@pytest.fixture
def one_thread():
    """torch at one thread for the test (timing-independent kernels, and fair to a busy machine)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
