"""Config helpers shared by the entry points: validation at start-up with clear messages."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


def to_dict(cfg: DictConfig | dict) -> dict[str, Any]:
    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)


def group_options(group: str) -> list[str]:
    """Option names of a config group (the YAML file names)."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def ensure_render_backend() -> None:
    """Headless rendering: EGL is the backend that works without a display (osmesa/glfw do not here)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


def validate(cfg: DictConfig, entry: str) -> None:
    """Start-up checks of a composed config (vil.validate.validate): ranges, unknown keys, cameras."""
    from vil.validate import validate as _validate

    _validate(cfg, entry)


# --- sweep cell folders -------------------------------------------------------------------------
# A cell's folder is named by what tells it apart from its neighbours: the keys a sweep varies, plus
# the keys that name a method and its task and seed whenever they are given. Constant overrides
# (`paths.data_dir=...`, `trainer.max_steps=...`) go into the cell's config, not into its name.
IDENTITY_KEYS = ("experiment", "mechanism", "task", "seed")
SWEPT_ENV = "VIL_SWEPT_KEYS"  # set by SweptKeys in the process that launches the multirun


def _parse(lines: list[str]):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return OverridesParser.create().parse_overrides(list(lines))


def swept_keys(task_overrides: list[str], sweeper_params: dict[str, Any] | None) -> list[str]:
    """Keys a multirun varies: command-line sweeps (`seed=0,1,2`) and the sweeper's own params."""
    lines = list(task_overrides) + [f"{k}={v}" for k, v in (sweeper_params or {}).items()]
    return sorted({o.key_or_group for o in _parse(lines) if o.is_sweep_override()})


def cell_dirname(task_overrides: list[str], swept: list[str], exclude: list[str]) -> str:
    """Hydra's `override_dirname` (sorted `k=v` lines joined by commas) over the naming keys only."""
    keep = set(IDENTITY_KEYS) | set(swept)
    lines = [
        o.input_line
        for o in _parse(task_overrides)
        if o.key_or_group in keep and o.key_or_group not in set(exclude)
    ]
    return ",".join(sorted(lines)) or "default"


def _cell_dirname_resolver() -> str:
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    exclude = list(hc.job.config.override_dirname.exclude_keys or [])
    env = os.environ.get(SWEPT_ENV)
    if env is not None:
        swept = [k for k in env.split(",") if k]
    else:  # launched without the callback (a custom launcher path): the sweeper's own params
        params = OmegaConf.to_container(hc.sweeper.params) if hc.sweeper.get("params") else {}
        swept = swept_keys([], params)
    return cell_dirname(list(hc.overrides.task), swept, exclude)


OmegaConf.register_new_resolver("vil_cell_dirname", _cell_dirname_resolver, replace=True)


try:
    from hydra.experimental.callback import Callback as _Callback
except ImportError:  # pragma: no cover - hydra is a dependency
    _Callback = object


class SweptKeys(_Callback):
    """Hydra callback: before a multirun launches, record which keys it sweeps (for cell names).

    The jobs' own configs only hold their single values, so the launching process passes the swept
    keys on in the environment (inherited by joblib workers and by SLURM jobs, which export it)."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        hc = config.hydra
        params = OmegaConf.to_container(hc.sweeper.params) if hc.sweeper.get("params") else {}
        os.environ[SWEPT_ENV] = ",".join(swept_keys(list(hc.overrides.task), params))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        os.environ.pop(SWEPT_ENV, None)
