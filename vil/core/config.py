"""The one place that reads the project's configs: `compose` (Hydra's composition of `conf/`, inside
or outside a running Hydra app), the option names of a config group, what a mechanism states (its
pretrained trunk's recipe and file), console verbosity, and the sweep cells' folder names."""

from __future__ import annotations

import copy
import functools
import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf


def _conf_dir() -> Path:
    """The project's configs: `conf/` at the top of the repository (a source checkout or an editable
    install), or the copy a wheel ships inside the package (`vil/conf`, pyproject's `vil.conf`)."""
    here = Path(__file__).resolve().parents[1]  # the vil package (this file is vil/core/config.py)
    for d in (here / "conf", here.parent / "conf"):
        if (d / "train.yaml").is_file():
            return d
    raise FileNotFoundError(
        f"vil's configs are missing: neither {here / 'conf'} nor {here.parent / 'conf'} exists"
    )


CONF_DIR = _conf_dir()


def to_dict(cfg: DictConfig | dict) -> dict[str, Any]:
    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)


def group_options(group: str) -> list[str]:
    """Option names of a config group (the YAML file names)."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


# --- the key index (for typo checks: vil.core.validate) --------------------------------------------------
# Every dotted key some config file defines, read from the files themselves (their `@package` lines and
# the `group@package` placements of defaults lists), so a `+second=3` typo is caught with close matches.
def _package(path: Path) -> str | None:
    """The package a config file's content lands at by default (None: a Hydra-internal file)."""
    rel = path.relative_to(CONF_DIR)
    if rel.parts[0] == "hydra":
        return None
    group = ".".join(rel.parts[:-1])
    with open(path) as fh:
        for line in fh:
            m = re.match(r"^#\s*@package\s+(\S+)", line)
            if m:
                pkg = m.group(1)
                if pkg == "_global_":
                    return ""
                if pkg.startswith("_global_."):
                    return pkg[len("_global_.") :]
                return pkg.replace("_group_", group)
            if line.strip() and not line.startswith("#"):
                break
    return group


def _join(*parts: str) -> str:
    return ".".join(p for p in parts if p)


def _walk(d: Any, prefix: str, keys: set[str], free: set[str], top: bool = True) -> None:
    if not isinstance(d, dict):
        return
    for k, v in d.items():
        if k == "defaults" and top:  # a file's defaults list, not a key
            continue
        p = _join(prefix, str(k))
        keys.add(p)
        if v is None or v == {}:
            free.add(p)  # free-form (a mapping the user may fill, or null that may become one)
        elif isinstance(v, dict):
            _walk(v, p, keys, free, top=False)


@functools.lru_cache(maxsize=4)
def _index(conf_dir: str, stamp: float) -> tuple[frozenset[str], frozenset[str], frozenset[str]]:
    del stamp  # in the cache key only: a changed conf/ is read again
    files = {p: _package(p) for p in sorted(Path(conf_dir).rglob("*.yaml"))}
    content = {p: yaml.safe_load(p.read_text()) or {} for p, pkg in files.items() if pkg is not None}
    placements: dict[Path, set[str]] = {p: {files[p]} for p in content}
    # defaults entries `/group@pkg: option` place a group's files elsewhere (relative to the includer)
    for p, d in content.items():
        for entry in d.get("defaults") or [] if isinstance(d, dict) else []:
            if not isinstance(entry, dict):
                continue
            for k in entry:
                spec = re.sub(r"^(override|optional)\s+", "", str(k)).strip()
                if "@" not in spec:
                    continue
                group, pkg = spec.split("@", 1)
                gdir = (CONF_DIR / group.lstrip("/")) if group.startswith("/") else (p.parent / group)
                target = (
                    pkg[len("_global_") :].lstrip(".") if pkg.startswith("_global_") else _join(files[p], pkg)
                )
                for q in gdir.glob("*.yaml"):
                    if q in placements:
                        placements[q].add(target)
    keys: set[str] = set()
    free: set[str] = set()
    for p, d in content.items():
        for prefix in placements[p]:
            for i in range(1, len(prefix.split(".")) + 1 if prefix else 0):
                keys.add(".".join(prefix.split(".")[:i]))
            _walk(d, prefix, keys, free)
    groups = {".".join(q.relative_to(conf_dir).parts) for q in Path(conf_dir).rglob("*") if q.is_dir()}
    return frozenset(keys), frozenset(free), frozenset(groups)


# `loader.<key>` (train.yaml: how training reads the data) was `data.<key>` before the training side
# got its own block, `loader.workers` as `data.loader_workers`: run fingerprints fold it back
# (vil.training.runs), and an override of the old key is told the new one (vil.core.validate)
LOADER_WAS_DATA = {"workers": "loader_workers"}


def loader_key_before(key: str) -> str:
    """`loader.<k>`'s old name under `data` (`loader.workers` -> `data.loader_workers`)."""
    leaf = key.removeprefix("loader.")
    return f"data.{LOADER_WAS_DATA.get(leaf, leaf)}"


def known_keys() -> tuple[frozenset[str], frozenset[str], frozenset[str]]:
    """(every dotted key some config file defines, free-form keys, config group names)."""
    stamp = max((p.stat().st_mtime for p in CONF_DIR.rglob("*.yaml")), default=0.0)
    return _index(str(CONF_DIR), stamp)


def ensure_render_backend() -> None:
    """Headless rendering: EGL is the backend that works without a display (osmesa/glfw do not here)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


def compose(config_name: str, overrides: Sequence[str] = (), with_hydra: bool = False) -> DictConfig:
    """A root config of `conf/` composed by Hydra with `overrides`, as its entry point would see it
    (inside a running Hydra app through that app's Hydra, else through a temporary one).
    `with_hydra`: with its `hydra:` node (the sweeper's parameters, the launcher)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    kw = dict(config_name=config_name, overrides=list(overrides), return_hydra_config=with_hydra)
    if GlobalHydra.instance().is_initialized():
        return hydra_compose(**kw)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose(**kw)


def group_option(group: str, name: str) -> dict[str, Any]:
    """One option of a config group, composed by Hydra (its defaults and interpolations applied) and
    resolved: `group_option("viewpoint", "symmetric")`. An unknown name lists the valid ones."""
    valid = group_options(group)
    if str(name) not in valid:
        raise ValueError(f"unknown {group} {name!r}; valid {group} options: {valid}")
    return copy.deepcopy(_group_option(group, str(name)))


@functools.cache
def _group_option(group: str, name: str) -> dict[str, Any]:
    c = OmegaConf.to_container(compose(None, [f"+{group}={name}"]), resolve=True)
    node: Any = c
    for part in group.split("/"):  # a nested group (`preprocess/inpainter`) lands at its dotted path
        if not (isinstance(node, dict) and part in node):
            return c  # a `@package _global_` option merges at the root
        node = node[part]
    return node


def option_class(group: str, node: Mapping[str, Any], key: str = "name") -> type:
    """The class a config option builds: its `_target_`, or for a config saved before `_target_` was
    in the YAML (a run folder's copy, a hand-written dict), the `_target_` of the group's option that
    `node[key]` names (an unknown name lists the valid options)."""
    from hydra.utils import get_class

    target = node.get("_target_")
    if not target:
        if node.get(key) is None:
            raise ValueError(
                f"a {group} config needs `_target_` or `{key}`; valid {key}s: {group_options(group)}"
            )
        target = group_option(group, str(node[key]))["_target_"]
    return get_class(str(target))


def drop_builtin_targets(node: Any) -> Any:
    """`node` (a resolved config as plain dicts and lists, changed in place and returned) without the
    `_target_` of a built-in class (`vil.…`) beside the option's `name` or `kind`: building it checks
    that the class is the one the name names, and configs saved before `_target_` was in the YAML keep
    their identity (run fingerprints, aligned-data folders). A user's own class stays."""
    if isinstance(node, dict):
        if str(node.get("_target_", "")).startswith("vil.") and ("name" in node or "kind" in node):
            node.pop("_target_")
        for v in node.values():
            drop_builtin_targets(v)
    elif isinstance(node, list):
        for v in node:
            drop_builtin_targets(v)
    return node


def sweep_columns(sweep: str) -> dict[str, str]:
    """The experiments a sweep config sweeps (`conf/sweep/<sweep>.yaml`'s `hydra.sweeper.params.
    experiment`, in its order) -> their labels (`sweep.labels`; an unlabelled one keeps its name)."""
    valid = group_options("sweep")
    if sweep not in valid:
        raise ValueError(f"unknown sweep {sweep!r}; valid sweep options: {valid}")
    return dict(_sweep_columns(sweep))


@functools.cache
def _sweep_columns(sweep: str) -> tuple[tuple[str, str], ...]:
    c = compose("train", [f"+sweep={sweep}"], with_hydra=True)
    swept = str(c.hydra.sweeper.params.get("experiment", ""))
    labels = OmegaConf.to_container(c.sweep.get("labels") or {})
    return tuple((e, str(labels.get(e, e))) for e in (x.strip() for x in swept.split(",")) if e)


@functools.cache
def _mechanism_part(mechanism: str, root: str | None) -> tuple[str | None, str | None]:
    """(its `trunk` as JSON, its `pretrain_weights`) of a training config with this mechanism."""
    if mechanism not in group_options("mechanism"):
        return None, None
    over = [f"mechanism={mechanism}"] + ([f"paths.root_dir={root}"] if root is not None else [])
    c = compose("train", over)
    trunk = OmegaConf.to_container(c.trunk, resolve=True) if c.get("trunk") is not None else None
    weights = str(c.pretrain_weights) if trunk is not None and c.get("pretrain_weights") else None
    return (json.dumps(trunk) if trunk is not None else None), weights


def stated_trunk(mechanism: str) -> dict[str, Any] | None:
    """The `trunk` recipe a mechanism states (`conf/mechanism/<it>.yaml` over the ones it inherits),
    or None for a mechanism without a pretrained trunk."""
    trunk, _ = _mechanism_part(str(mechanism), None)
    return json.loads(trunk) if trunk is not None else None


def trunk_mechanisms() -> list[str]:
    """The mechanisms whose config (or one it inherits) states a `trunk` recipe."""
    return [m for m in group_options("mechanism") if stated_trunk(m)]


def trunk_file(mechanism: str, root: str | None = None) -> Path:
    """The weights file `mechanism`'s policy reads (`pretrain_weights`, which `python -m vil.pretrain
    mechanism=<it>` writes), under `paths.root_dir=root` (default: conf/paths')."""
    _, weights = _mechanism_part(str(mechanism), root)
    if weights is None:
        raise ValueError(
            f"mechanism {mechanism!r} has no pretrained trunk; choose one of {trunk_mechanisms()}"
        )
    return Path(weights)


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
    from omegaconf.errors import MissingMandatoryValue

    try:
        from hydra.core.hydra_config import HydraConfig

        num = int(HydraConfig.get().job.num)
    except (
        ValueError,
        TypeError,
        AttributeError,
        MissingMandatoryValue,
    ):  # no Hydra, or a config with no job number
        return ""
    total = os.environ.get(JOBS_ENV)
    return f"[job {num + 1}/{total}] " if total else f"[job {num + 1}] "
