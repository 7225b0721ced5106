"""Start-up validation of a composed config, run once as the first step of every entry point.
`validate(cfg, entry)` checks, before any work or write, value ranges (counts and image sizes >= 1,
fractions in (0, 1], threads >= 1, workers >= 0, a few enumerations), unknown keys (every key must be
defined by a file under conf/, so the typo `+trainer.max_step=5` is not silently ignored; the error
names the override that added it and the close matches; config groups such as `+sweep=table1` pass) and
camera mappings (no camera twice in `task.egocentric`, nor the viewpoint's exocentric camera among
them). Every problem is reported at once, with key, value and what is valid, in one `ConfigError`. User
guide: docs/architecture.md (Validation at start-up)."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from vil.core.config import _join, known_keys, loader_key_before, set_verbosity
from vil.core.errors import ConfigError

__all__ = ["ConfigError", "validate", "known_keys", "ENTRIES"]

# entry -> its root config conf/<entry>.yaml
ENTRIES = ("train", "collect", "eval", "pretrain", "calibrate", "export")


# ------------------------------------------------------------------------------------- value ranges
@dataclass(frozen=True)
class Rule:
    key: str
    kind: type = int  # int | float
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # (lo, ...] instead of [lo, ...]
    nullable: bool = False

    def range_text(self) -> str:
        what = "an integer" if self.kind is int else "a number"
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"<= {self.hi:g}")
        if self.lo is not None and self.hi is not None:
            rng = f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"
        else:
            rng = " ".join(parts)
        return f"{what} {rng}" + (" (or null)" if self.nullable else "")

    def check(self, value: Any) -> str | None:
        if value is None:
            return None if self.nullable else "must not be null"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return "has the wrong type"
        if self.kind is int and not isinstance(value, int):
            return "is not an integer"
        if not math.isfinite(value):
            return "is not finite"
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return "is out of range"
        if self.hi is not None and value > self.hi:
            return "is out of range"
        return None


def _counts(*keys: str, nullable: bool = False, lo: int = 1) -> list[Rule]:
    return [Rule(k, int, lo, nullable=nullable) for k in keys]


# Keys absent from a config are skipped, so one table serves every entry point.
RULES: list[Rule] = [
    # counts >= 1
    *_counts(
        "data.num_episodes",
        "loader.val_frames_per_episode",
        "loader.feature_stat_frames",
        "loader.feature_batch",
        "trainer.max_steps",
        "trainer.batch_size",
        "trainer.steps_per_epoch",
        "trainer.ckpt_every",
        "trainer.num_nodes",
        "policy.chunk_size",
        "policy.hidden",
        "policy.heads",
        "n_trials",
        "video_stride",
        "sweep.n_trials",
        "pretrain.steps",
        "pretrain.batch",
        "pretrain.checkpoint_every",
        "pretrain.proj_dim",
        "render.episodes",
        "render.every",
    ),
    *_counts(
        "trainer.epochs",
        "max_steps",
        "query_every",
        "sweep.max_steps",
        "policy.query_every",
        "task.episode_len",
        "task.eval_len",
        nullable=True,
    ),
    Rule("render.views", int, 2),  # the two positives of the contrastive loss
    # image sizes
    *_counts("data.height", "data.width", "render.height", "render.width"),
    # fractions / probabilities in (0, 1]
    Rule("loader.train_split", float, 0.0, 1.0, lo_open=True),
    # threads >= 1, workers >= 0, other non-negative counts
    *_counts("threads"),
    *_counts(
        "data.workers",
        "loader.workers",
        "data.multisample",
        "data.seed_offset",
        "loader.split_seed",
        "workers",
        "videos",
        "sweep.videos",
        "sweep.eval_workers",
        "sweep.eval_seed",
        "render.seed_offset",
        "pretrain.warmup",
        "policy.warmup_steps",
        lo=0,
    ),
    # positive / non-negative reals
    Rule("policy.optimizer.lr", float, 0.0, lo_open=True),
    Rule("policy.lr_backbone", float, 0.0),
    Rule("pretrain.lr", float, 0.0, lo_open=True),
    Rule("pretrain.temperature", float, 0.0, lo_open=True),
    Rule("pretrain.weight_decay", float, 0.0),
]

CHOICES: dict[str, tuple[str, ...]] = {
    "trainer.epoch_mode": ("steps", "episodes"),
    "data.codec": ("gzip", "lzf", "jpeg"),
    "loader.frame_source": ("cache", "episodes"),
    "checkpoint": ("final", "last", "best"),
}

_MISSING = object()


def _select(cfg: DictConfig, key: str) -> Any:
    """The resolved value at `key`, or _MISSING where absent, `???` or not resolvable here."""
    parent, _, leaf = key.rpartition(".")
    try:
        node = OmegaConf.select(cfg, parent, default=None) if parent else cfg
        if not isinstance(node, DictConfig) or leaf not in node or OmegaConf.is_missing(node, leaf):
            return _MISSING
        return node[leaf]
    except Exception:  # an interpolation that needs what only the running job has
        return _MISSING


def _range_errors(cfg: DictConfig) -> list[str]:
    errors = []
    for rule in RULES:
        v = _select(cfg, rule.key)
        if v is _MISSING:
            continue
        why = rule.check(v)
        if why:
            errors.append(f"{rule.key}={v!r} {why}: valid values are {rule.range_text()}")
    for key, valid in CHOICES.items():
        v = _select(cfg, key)
        if v is not _MISSING and v not in valid:
            errors.append(f"{key}={v!r} is not a valid choice: valid choices are {list(valid)}")
    return errors


# --------------------------------------------------------------------------------------- camera maps
def _names(v: Any) -> list[str] | None:
    if v is _MISSING or v is None:
        return None
    if isinstance(v, (list, tuple, ListConfig)):
        return [str(x) for x in v]
    return [str(v)]


def _repeats(xs: list[str]) -> list[str]:
    seen, dup = set(), []
    for x in xs:
        if x in seen and x not in dup:
            dup.append(x)
        seen.add(x)
    return dup


def _camera_errors(cfg: DictConfig, entry: str) -> list[str]:
    if entry not in ("train", "collect"):
        return []
    errors = []
    ego = _names(_select(cfg, "task.egocentric")) or []
    exo_v = _select(cfg, "viewpoint.name")
    exo = None if exo_v in (_MISSING, None) else str(exo_v)
    if dup := _repeats(ego):
        errors.append(
            f"task.egocentric={ego} lists {dup} more than once: each camera may appear once "
            "(valid: distinct camera names)"
        )
    if exo is not None and exo in ego:
        errors.append(
            f"the exocentric camera {exo!r} (viewpoint.name, the training view) is also in "
            f"task.egocentric={ego}: the cameras would be {[*ego, exo]}, one camera mapped twice; "
            f"task.egocentric must not contain the exocentric camera (choose other names or another viewpoint)"
        )
    extra = _names(_select(cfg, "data.extra_cameras")) or []
    if dup := _repeats(extra):
        errors.append(f"data.extra_cameras={extra} lists {dup} more than once: each camera may appear once")
    if both := [c for c in extra if c in ego]:
        errors.append(
            f"data.extra_cameras={extra} repeats the egocentric cameras {both} (task.egocentric={ego}): "
            "each camera may appear once"
        )
    views = _names(_select(cfg, "data.train_views")) or []
    if dup := _repeats(views):
        errors.append(f"data.train_views={views} lists {dup} more than once: each view may appear once")
    return errors


# --------------------------------------------------------------------------------------- unknown keys
def _cfg_keys(node: DictConfig, prefix: str = "") -> Iterator[str]:
    for k in node.keys():
        p = _join(prefix, str(k))
        yield p
        child = node._get_node(k)
        if isinstance(child, DictConfig) and not child._is_none() and not child._is_interpolation():
            yield from _cfg_keys(child, p)


def _hydra_overrides(entry: str) -> list[str]:
    """The command line's overrides when `cfg` is the running Hydra job's own config."""
    try:
        from hydra.core.hydra_config import HydraConfig

        if not HydraConfig.initialized():
            return []
        hc = HydraConfig.get()
        if hc.job.config_name != entry:
            return []
        return list(hc.overrides.task)
    except Exception:
        return []


def _added_by(key: str, overrides: list[str]) -> str | None:
    """The `+`/`++` override that added `key` (or the mapping above it)."""
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception:
        return None
    for o in parsed:
        if not (o.is_add() or o.is_force_add()):
            continue
        k = o.key_or_group
        if key == k or key.startswith(k + "."):
            return o.input_line
    return None


def _unknown_key_errors(cfg: DictConfig, entry: str) -> list[str]:
    keys, free, _ = known_keys()
    overrides = _hydra_overrides(entry)
    errors = []
    for p in _cfg_keys(cfg):
        if p == "hydra" or p.startswith("hydra.") or p in keys:
            continue
        parts = p.split(".")
        if any(".".join(parts[:i]) in free for i in range(1, len(parts))):
            continue  # inside a free-form mapping (e.g. data.script)
        parent_parts = parts[:-1]
        if parent_parts and ".".join(parent_parts) not in keys:
            continue  # reported at its first unknown level
        parent = ".".join(parent_parts)
        node = OmegaConf.select(cfg, parent) if parent else cfg
        here = {str(k) for k in node.keys()} if isinstance(node, DictConfig) else set()
        valid = sorted(k for k in here if _join(parent, k) in keys)  # what this config has at that level
        defined = {
            k[len(parent) + 1 :] if parent else k for k in keys if not parent or k.startswith(parent + ".")
        }
        close = difflib.get_close_matches(
            parts[-1], sorted(set(valid) | {d for d in defined if "." not in d}), n=3, cutoff=0.6
        )
        where = f"under '{parent}'" if parent else "at the top level"
        origin = _added_by(p, overrides)
        src = f" (added by the override '{origin}')" if origin else ""
        hint = f"did you mean {' or '.join(repr(_join(parent, c)) for c in close)}? " if close else ""
        moved = [k for k in keys if k.startswith("loader.") and loader_key_before(k) == p]
        if moved:  # a training key of `data` before the loader block
            hint = f"it is '{moved[0]}' now; "
        errors.append(
            f"unknown config key '{p}'{src}: no config file under conf/ defines it; {hint}"
            f"valid keys {where}: {valid}"
        )
    return errors


# --------------------------------------------------------------------------------------------- entry
def validate(cfg: DictConfig, entry: str) -> None:
    """Check a composed config of entry point `entry` (one of ENTRIES) before anything runs; raises
    ConfigError listing every problem found."""
    if entry not in ENTRIES:
        raise ValueError(f"unknown entry point {entry!r}; valid: {list(ENTRIES)}")
    if not isinstance(cfg, DictConfig):
        cfg = OmegaConf.create(cfg)
    errors = [*_unknown_key_errors(cfg, entry), *_range_errors(cfg), *_camera_errors(cfg, entry)]
    if errors:
        lines = "\n".join(f"  - {e}" for e in errors)
        raise ConfigError(f"invalid configuration for vil.{entry} ({len(errors)} problem(s)):\n{lines}")


def startup(cfg: DictConfig, entry: str) -> None:
    """Start-up of an entry point: the console's verbosity (`verbose`), then the checks of the composed
    config (`validate`: ranges, unknown keys, cameras)."""
    set_verbosity(bool(cfg.get("verbose", False)), lightning=entry in ("train", "eval", "pretrain"))
    validate(cfg, entry)
