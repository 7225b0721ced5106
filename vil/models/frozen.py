"""Checkpoints without frozen trunks.
A frozen trunk never changes in training and is rebuilt exactly from the run's config (random init
seeded by `init_seed`, pretrained weights from their enum or file), so checkpoints and `policy.pt` keep
only a digest of its tensors (a quick-preset `act` policy has 27.5 M parameters, of which 5.2 M train; a
smoke `vil` file shrinks 157 MB → 1.8 MB). Loading rebuilds the policy from its config, checks the
digest and fills the tensors in; a mismatch (a changed weights file, a torchvision whose init differs)
is an error, never a silently different policy, and older files that still hold the frozen tensors load
as before. User guide: docs/architecture.md (A run folder and its identity)."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping

import torch
from torch import nn

__all__ = ["FrozenMismatch", "frozen_keys", "frozen_digest", "strip_frozen", "fill_frozen"]


class FrozenMismatch(RuntimeError):
    pass


def frozen_keys(policy: nn.Module, prefix: str = "") -> list[str]:
    """State-dict keys (with `prefix`) of every frozen backbone trunk in `policy`, sorted."""
    from vil.models.backbones import Backbone

    heads = [
        f"{name}.trunk." if name else "trunk."
        for name, m in policy.named_modules(remove_duplicate=False)
        if isinstance(m, Backbone) and m.freeze
    ]
    if not heads:
        return []
    return sorted(prefix + k for k in policy.state_dict() if any(k.startswith(h) for h in heads))


def frozen_digest(state: Mapping[str, torch.Tensor], keys: list[str]) -> str:
    h = hashlib.blake2b(digest_size=16)
    for k in keys:
        t = state[k].detach().cpu().contiguous()
        h.update(k.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def strip_frozen(state: dict, keys: list[str]) -> tuple[dict, dict]:
    """(state without `keys`, record {"keys": n, "digest": d}) for a checkpoint."""
    record = {"keys": len(keys), "digest": frozen_digest(state, keys)}
    drop = set(keys)
    return {k: v for k, v in state.items() if k not in drop}, record


def fill_frozen(
    state: dict, rebuilt: Mapping[str, torch.Tensor], keys: list[str], record: dict | None
) -> dict:
    """`state` completed with the frozen tensors of a freshly rebuilt model, checked against `record`.

    `state` that already holds every frozen key (an older checkpoint) is returned unchanged."""
    missing = [k for k in keys if k not in state]
    if not missing:
        return state
    if record is None:
        raise FrozenMismatch(
            f"checkpoint lacks {len(missing)} frozen trunk tensors (e.g. {missing[0]}) and no digest"
        )
    got = frozen_digest(rebuilt, keys)
    if len(keys) != int(record["keys"]) or got != record["digest"]:
        raise FrozenMismatch(
            f"the rebuilt frozen backbones differ from those the policy was trained with "
            f"(digest {got} over {len(keys)} tensors, recorded {record['digest']} over {record['keys']}): "
            "was the weights file, the init seed or the torchvision version changed?"
        )
    return {**state, **{k: rebuilt[k] for k in missing}}
