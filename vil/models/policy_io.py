"""Policies from configs and from run folders: `build_policy` (a resolved run config -> policy +
normaliser) and `load_policy` (a finished run folder -> the policy it trained). What the trainer,
the evaluator and the real-robot deployment share, so none of them imports another's entry point."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from vil.core.config import to_dict
from vil.core.errors import BadFileError, ConfigError, MissingFileError
from vil.core.io import load_blob

__all__ = [
    "encoder_config",
    "describe_weights",
    "policy_class",
    "build_policy",
    "load_policy",
    "read_checkpoint",
]


def encoder_config(cfg: DictConfig) -> dict[str, Any]:
    """The encoder section as the policy is built from it: each side's `freeze` after the preset's
    `freeze_backbones` (a side marked `finetune` trains whatever the preset says), a trained trunk's
    `lr` from the top-level `trunk_lr` where its backbone sets none, one spelling of random init."""
    enc = to_dict(cfg.encoder)
    for side in ("egocentric", "exocentric"):
        b = enc.get(side)
        if not b:
            continue
        if b.get("finetune"):  # trained even where a preset freezes every backbone (freeze_backbones)
            b["freeze"] = False
        elif cfg.get("freeze_backbones") is not None:
            b["freeze"] = bool(cfg.freeze_backbones)
        if not b.get("freeze", True) and b.get("lr") is None and cfg.get("trunk_lr") is not None:
            b["lr"] = float(
                cfg.trunk_lr
            )  # a recipe's lr for every trained trunk (conf/train_recipe/trained.yaml)
        if b.get("weights") in ("random", "none", "null", ""):
            b["weights"] = None  # one spelling of random init (runs' fingerprints and caches agree)
    return enc


def policy_class(p: dict[str, Any]) -> type:
    """The class a policy config names: its `_target_` (conf/policy/<name>.yaml), or for a run saved
    before `_target_` was in the YAML, the class the option of its `name` names."""
    from vil.core.config import option_class

    cls = option_class("policy", p)  # an unknown name lists the valid ones
    target = p.get("_target_") or cls.__module__ + "." + cls.__qualname__
    if getattr(cls, "name", None) != p["name"]:
        raise ValueError(
            f"policy {p['name']!r}: _target_={target!r} is {getattr(cls, 'name', cls.__name__)!r}; "
            "the option's name must be the class's `name`"
        )
    return cls


def build_policy(cfg: dict[str, Any], state_dim: int, action_dim: int):
    """Policy + normaliser from a resolved run config (what `load_policy` also uses). The policy's
    class comes from `policy._target_`; its architecture is the config keys its constructor takes
    (the rest of `policy` is the training recipe: optimiser, schedule, evaluation cadence)."""
    import inspect

    from vil.models.encoder import build_encoder
    from vil.models.normalizer import Normalizer

    p = cfg["policy"]
    cls = policy_class(p)
    encoder = build_encoder(
        cfg["encoder_resolved"],
        cfg["task"]["egocentric"],
        cfg["viewpoint"]["name"],
        p["hidden"],
        p.get("crop"),
        image_hw=(cfg["data"].get("height"), cfg["data"].get("width")) if cfg["data"].get("height") else None,
    )
    params = list(inspect.signature(cls).parameters)[3:]  # after (encoder, state_dim, action_dim)
    policy = cls(encoder, state_dim, action_dim, **{k: p[k] for k in params if k in p})
    return policy, Normalizer(state_dim, action_dim, mode=cls.normalizer_mode)


def describe_weights(enc: dict) -> str:
    """`egocentric=resnet18:random-init(seed 0):frozen, exocentric=...`: what every result states."""
    parts = []
    for side in ("egocentric", "exocentric"):
        b = enc.get(side)
        if b:
            w = b.get("weights") or f"random-init(seed {b.get('init_seed', 0)})"
            parts.append(f"{side}={b['name']}:{w}:{'frozen' if b.get('freeze', True) else 'trained'}")
    return ", ".join(parts)


def read_checkpoint(path: Path, keys: tuple[str, ...], trust_pickle: bool = False) -> dict[str, Any]:
    """A run's policy.pt or Lightning checkpoint, read without running code (`load_blob`); a file that
    is truncated, corrupt or lacks `keys` raises BadFileError naming it and what to do."""
    what = "policy.pt" if path.name == "policy.pt" else "checkpoint"
    fix = (
        f"copy the run folder again if it came from elsewhere, else delete the {what} and rerun the "
        "training command (python -m vil.train ... resumes from checkpoints/last.ckpt)"
    )
    blob = load_blob(path, trust_pickle, fix=fix)
    lack = [k for k in keys if k not in blob] if isinstance(blob, dict) else list(keys)
    if lack:
        held = sorted(map(str, blob))[:8] if isinstance(blob, dict) else type(blob).__name__
        raise BadFileError(f"not a vil {what}: {path} lacks {lack} (it holds {held}), {fix}")
    return blob


def load_policy(
    run_dir: str | Path, checkpoint: str = "final", device: str | None = None, trust_pickle: bool = False
):
    """(policy in eval mode, normaliser, run config) from a run folder alone.

    checkpoint: "final" (policy.pt), or the name of a Lightning checkpoint of the same run
    ("last", "best", or any other file in checkpoints/). device: where the policy and normaliser go
    (default: the CPU); files are always read onto the CPU first, so a GPU-trained run loads anywhere.
    Files are read with `torch.load(weights_only=True)` (no code runs); one that needs unpickling is
    refused (`UnsafeFileError`) unless `trust_pickle` (see `load_blob`)."""
    run_dir = Path(run_dir)
    f = run_dir / "policy.pt"
    if not f.is_file():
        raise MissingFileError(f"{run_dir}: no policy.pt (is this a finished vil.train run folder?)")
    blob = read_checkpoint(f, ("config", "state_dict", "normalizer"), trust_pickle)
    cfg = blob["config"]
    policy, norm = build_policy(cfg, cfg["dataset"]["state_dim"], cfg["dataset"]["action_dim"])
    from vil.models.frozen import fill_frozen, frozen_keys

    keys = frozen_keys(policy)
    if checkpoint == "final":
        policy.load_state_dict(fill_frozen(blob["state_dict"], policy.state_dict(), keys, blob.get("frozen")))
        norm.load_state_dict(blob["normalizer"])
    else:
        f = run_dir / "checkpoints" / (checkpoint if checkpoint.endswith(".ckpt") else f"{checkpoint}.ckpt")
        if not f.is_file():
            valid = ["final", *sorted(p.stem for p in (run_dir / "checkpoints").glob("*.ckpt"))]
            raise ConfigError(f"unknown checkpoint {checkpoint!r} in {run_dir}; valid: {valid}")
        ck = read_checkpoint(f, ("state_dict",), trust_pickle)
        # a checkpoint's frozen-trunk digest is over the LightningModule's names ("policy." + key)
        rebuilt = {f"policy.{k}": v for k, v in policy.state_dict().items()}
        sd = fill_frozen(ck["state_dict"], rebuilt, [f"policy.{k}" for k in keys], ck.get("frozen"))
        policy.load_state_dict({k[len("policy.") :]: v for k, v in sd.items() if k.startswith("policy.")})
        norm.load_state_dict(
            {k[len("normalizer.") :]: v for k, v in sd.items() if k.startswith("normalizer.")}
        )
        cfg = {**cfg, "checkpoint_step": int(ck.get("global_step", -1))}
    if device is not None:
        policy, norm = policy.to(device), norm.to(device)
    return policy.eval(), norm.eval(), cfg
