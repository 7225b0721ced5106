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
