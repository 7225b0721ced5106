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
    """Start-up of an entry point: the console's verbosity (`verbose`), then the checks of the composed
    config (vil.validate.validate: ranges, unknown keys, cameras)."""
    from vil.validate import validate as _validate

    set_verbosity(bool(cfg.get("verbose", False)), lightning=entry in ("train", "eval", "pretrain"))
    _validate(cfg, entry)


# libraries whose INFO lines (Lightning's "GPU available", tips, checkpoint notes, printed twice under
# Hydra's logging) are chatter for a user of vil; vil's own INFO lines are in its metrics files
CHATTY_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric", "pytorch_lightning",
                  "lightning_fabric", "torch", "timm", "matplotlib", "PIL", "h5py", "vil")  # fmt: skip


def set_verbosity(verbose: bool, lightning: bool = True) -> None:
    """verbose=false (the default): libraries log at WARNING and their deprecation notes are hidden;
    verbose=true: everything at INFO, every warning shown. `lightning`: import Lightning first (its
    import sets its loggers to INFO, which would undo a level set before it)."""
    import logging
    import warnings

    if lightning:
        try:
            import lightning.pytorch  # noqa: F401
        except ImportError:  # pragma: no cover
            pass

    level = logging.INFO if verbose else logging.WARNING
    for name in CHATTY_LOGGERS:
        logging.getLogger(name).setLevel(level)
    if verbose:
        return
    for module in ("lightning", "pytorch_lightning", "torch", "timm"):
        for category in (DeprecationWarning, FutureWarning):
            warnings.filterwarnings("ignore", category=category, module=module)
    try:
        from lightning.fabric.utilities.warnings import PossibleUserWarning

        warnings.filterwarnings("ignore", category=PossibleUserWarning)
    except ImportError:  # pragma: no cover
        pass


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
        os.environ[JOBS_ENV] = str(sweep_size(list(hc.overrides.task), params))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        os.environ.pop(SWEPT_ENV, None)
        os.environ.pop(JOBS_ENV, None)


JOBS_ENV = "VIL_SWEEP_JOBS"


def sweep_size(task_overrides: list[str], sweeper_params: dict[str, Any] | None) -> int:
    """How many jobs the basic sweeper makes: the product of the swept value counts (a command-line
    sweep of a key replaces the sweeper's params for it)."""
    lines = [f"{k}={v}" for k, v in (sweeper_params or {}).items()] + list(task_overrides)
    counts: dict[str, int] = {}
    for o in _parse(lines):
        counts[o.key_or_group] = len(list(o.sweep_string_iterator())) if o.is_sweep_override() else 1
    n = 1
    for c in counts.values():
        n *= c
    return n


def job_progress() -> str:
    """`[job 3/24]` inside a multirun job (Hydra's job number; the count from SweptKeys), else ''."""
    try:
        from hydra.core.hydra_config import HydraConfig

        num = int(HydraConfig.get().job.num)
    except (ValueError, TypeError, AttributeError):
        return ""
    total = os.environ.get(JOBS_ENV)
    return f"[job {num + 1}/{total}] " if total else f"[job {num + 1}] "
