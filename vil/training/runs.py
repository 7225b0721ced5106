"""A run folder's identity: the resolved config a run records (`resolve_run`, `resolved_config`), the
fingerprint of what determines its weights (`fingerprint`; `recipe` = the same without the seed), and
what happens to a folder holding a run of another configuration (`supersede`: moved aside, never
resumed or mixed). Used by the trainer, the sweep's skip-if-done check and the table."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from vil.core.config import drop_builtin_targets, loader_key_before, stated_trunk, to_dict
from vil.core.io import read_json
from vil.core.runtime import precision_for, provenance
from vil.models.policy_io import describe_weights, encoder_config

__all__ = ["resolve_run", "resolved_config", "fingerprint", "run_fingerprint", "supersede", "finished",
           "feature_stats_version", "FEATURE_STATS_VERSION",
           "SUPERSEDED"]  # fmt: skip

log = logging.getLogger(__name__)


def resolve_run(cfg: DictConfig) -> tuple[dict[str, Any], Any, Any]:
    """The run's resolved config (what config.yaml records), its dataset and device.

    Holds `config_fingerprint` (what determines the trained weights) and `recipe` (the same without
    the seed: what the seeds of one table cell share)."""
    from vil.data.dataset import load_dataset_info

    info = load_dataset_info(cfg.data.dir)
    tr = cfg.trainer
    precision, reason, caps = precision_for(str(tr.precision), str(tr.accelerator))
    dataset = {
        "dir": str(info.root),
        "state_dim": info.state_dim,
        "action_dim": info.action_dim,
        "action_spec": info.action_spec,
        "cameras": info.cameras,
    }
    runtime = {"precision_requested": str(tr.precision), "precision_reason": reason, **provenance(caps)}
    return resolved_config(cfg, dataset, precision, runtime), info, caps


def resolved_config(
    cfg: DictConfig, dataset: dict[str, Any], precision: str, runtime: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The run config as config.yaml records it, from the composed config, the dataset's shape and
    the precision that runs (what the fingerprint hashes, not `auto`): no file is read."""
    resolved = to_dict(cfg)
    resolved["encoder_resolved"] = encoder_config(cfg)
    resolved["weights"] = describe_weights(resolved["encoder_resolved"])
    resolved["trainer"]["precision"] = precision
    resolved["runtime"] = dict(runtime or {})
    resolved["dataset"] = dict(dataset)
    resolved["config_fingerprint"] = fingerprint(resolved)
    resolved["recipe"] = fingerprint(
        {k: v for k, v in resolved.items() if k not in ("seed", "config_fingerprint")}
    )
    return resolved


def run_fingerprint(run_dir: Path) -> str | None:
    """The fingerprint of the configuration a run folder holds (None: no run there, or too old to say)."""
    for name, key in (("config.yaml", "config_fingerprint"), ("metrics.json", "config_fingerprint")):
        f = Path(run_dir) / name
        if f.exists():
            d = OmegaConf.to_container(OmegaConf.load(f)) if name.endswith("yaml") else read_json(f)
            if d.get(key):
                return str(d[key])
    return None


SUPERSEDED = "_superseded"


def supersede(run_dir: Path, new_fingerprint: str) -> Path | None:
    """Move a run of another configuration out of `run_dir` (to `<parent>/_superseded/<name>@<its
    fingerprint>/`), so it is neither resumed from nor mixed with the new run. Returns where it went."""
    old = run_fingerprint(run_dir)
    if old is None or old == new_fingerprint:
        return None
    dest = run_dir.parent / SUPERSEDED / f"{run_dir.name}@{old}"
    n = 1
    while dest.exists():
        dest, n = run_dir.parent / SUPERSEDED / f"{run_dir.name}@{old}.{n}", n + 1
    dest.mkdir(parents=True)
    for item in list(run_dir.iterdir()):
        item.rename(dest / item.name)
    log.warning("%s: held a run of another configuration (%s, now %s); moved to %s", run_dir, old,
                new_fingerprint, dest)  # fmt: skip
    return dest


_VOLATILE = (
    "config_fingerprint",  # the hashes themselves (config.yaml records them)
    "recipe",
    "run_dir",
    "runtime",
    "threads",
    "verbose",
    "resume",
    "trainer.progress",
    "logger",
    "paths",
    "hydra",
    "sweep",
    "data.dir",
    # the `loader` block's keys are folded into `data` first (_fold_loader_into_data)
    "data.loader_workers",  # the batches are the same for any number of loader processes
    "data.frame_source",  # ... and whichever copy of the frames they are read from
    "policy.quick_budget",  # read by the preset into trainer.max_steps and the lr, which stay in the hash
    "policy.budgets",  # read by a recipe (conf/train_recipe/) into the trainer and optimiser keys, likewise
    "train_recipe",  # a training recipe's name and folder tag: what it sets is hashed where it lands
    "data.feature_batch",
    "data.shrink",  # a collection setting
)


def _fold_loader_into_data(d: dict[str, Any]) -> None:
    """`loader.<key>` back where it was, under `data` (vil.core.config.loader_key_before): a run keeps its
    identity across the move."""
    loader = d.pop("loader", None) or {}
    if loader:
        data = d.setdefault("data", {})
        for k, v in loader.items():
            data[loader_key_before(k).removeprefix("data.")] = v


# The recipe version of feature statistics: 2 = each camera slot's own (or pooled
# over a shared trunk's cameras, or none). Version 1 fitted one set per backbone from its first camera,
# so a shared trunk standardised every camera with the wrist camera's statistics.
FEATURE_STATS_VERSION = 2


def _feature_stats_identity(d: dict[str, Any]) -> None:
    """`encoder.feature_stats` in a cell's identity only where it changes the weights: with one trunk
    per camera, slot and pooled statistics are the version-1 numbers (the key is dropped, old cells keep
    their identity); a shared trunk's cameras, or `none`, train differently, so the key and the version
    stay in the hash and no such cell matches one trained before the fix."""
    changed = False
    for key in ("encoder", "encoder_resolved"):
        enc = d.get(key)
        if not isinstance(enc, dict) or "feature_stats" not in enc:
            continue
        if enc["feature_stats"] in ("slot", "pooled") and not enc.get("shared"):
            enc.pop("feature_stats")
        else:
            changed = True
    if changed:
        d["feature_stats_version"] = FEATURE_STATS_VERSION


def feature_stats_version(config: dict[str, Any]) -> int:
    """The feature-statistics recipe a run's resolved config was trained with: 1 (a shared trunk's
    cameras all standardised with the first camera's statistics) when it predates `feature_stats` and
    shares a trunk; otherwise the current version."""
    enc = config.get("encoder_resolved") or config.get("encoder") or {}
    return 1 if enc.get("shared") and "feature_stats" not in enc else FEATURE_STATS_VERSION


def fingerprint(resolved: dict[str, Any]) -> str:
    """Hash of what determines the trained weights (not where they go, threads or progress bars).
    Keys added after runs existed count only away from their neutral value, so an old run keeps its
    identity (tests/golden/cell_fingerprints.json holds the identities of the Table I cells)."""
    import hashlib

    d = json.loads(json.dumps(resolved, default=str))
    _fold_loader_into_data(d)
    for k in _VOLATILE:
        head, _, tail = k.partition(".")
        if tail:
            d.get(head, {}).pop(tail, None)
        else:
            d.pop(head, None)
    d.get("dataset", {}).pop("dir", None)
    d.get("dataset", {}).pop("aligned_dir", None)
    # options added after runs existed, at their neutral value: such a run's weights are unchanged
    if d.get("data", {}).get("appearance") == "robot":
        d["data"].pop("appearance")
    neutral = {"devices": 1, "num_nodes": 1, "strategy": "auto", "compile": False, "gradient_clip_val": None}
    for k, v in neutral.items():  # how the steps are run, at the single-process default
        if d.get("trainer", {}).get(k, v) == v:
            d.get("trainer", {}).pop(k, None)
    if d.get("data", {}).get("skip_bad_episodes") is False:  # added later; off = every episode, as before
        d["data"].pop("skip_bad_episodes")
    _feature_stats_identity(d)
    if d.get("trunk_lr", 0) is None:  # added with the recipes; unset = each backbone's own lr, as before
        d.pop("trunk_lr")
    policy_neutral = {
        "init": "torch",
        "decoder_norm": False,
        "l1_reduction": "valid",
    }  # ACT, before the parity recipe
    for k, v in policy_neutral.items():
        if d.get("policy", {}).get(k, v) == v:
            d.get("policy", {}).pop(k, None)
    if (d.get("preprocess") or {}).get("name", "none") == "none":
        d.pop("preprocess", None)
    if (d.get("mechanism") or {}).get("name", "none") == "none":
        d.pop("mechanism", None)
    if "trunk" in d:  # a pretrained trunk's recipe: neutral when it is the one its mechanism states
        if d["trunk"] == stated_trunk(d.get("mechanism", {}).get("name", "")):
            d.pop("trunk")
    drop_builtin_targets(d)
    return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def finished(run_dir: Path, config_fingerprint: str) -> dict[str, Any] | None:
    """metrics.json of a run in `run_dir` that finished with this configuration, else None."""
    f = run_dir / "metrics.json"
    if not (f.exists() and (run_dir / "policy.pt").exists()):
        return None
    m = read_json(f, "delete it and rerun the training: it is written again when the run ends")
    return m if m.get("status") == "done" and m.get("config_fingerprint") == config_fingerprint else None
