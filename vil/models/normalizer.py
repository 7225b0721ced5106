"""Per-dimension z-scoring of qpos and actions, fitted on the training split, saved with the policy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

__all__ = ["Normalizer"]


class Normalizer(nn.Module):
    """Buffers travel in the policy's state dict; `to_json` writes the same numbers for people.

    mode "zscore" (ACT): (x - mean) / max(std, std_min). mode "minmax" (Diffusion Policy): actions
    mapped to [-1, 1] with centre (max + min) / 2 and half-range (max - min) / 2 stored in the same
    buffers; qpos is z-scored in both modes.
    """

    def __init__(self, state_dim: int, action_dim: int, std_min: float = 1e-2, mode: str = "zscore"):
        super().__init__()
        if mode not in ("zscore", "minmax"):
            raise ValueError(f"unknown normaliser mode {mode!r}; valid: ['minmax', 'zscore']")
        self.std_min, self.mode = std_min, mode
        for k, n in (("qpos", state_dim), ("action", action_dim)):
            self.register_buffer(f"{k}_mean", torch.zeros(n))
            self.register_buffer(f"{k}_std", torch.ones(n))

    def fit(self, qpos: np.ndarray, action: np.ndarray) -> Normalizer:
        for k, x in (("qpos", qpos), ("action", action)):
            x = torch.as_tensor(np.asarray(x), dtype=torch.float32)
            if k == "action" and self.mode == "minmax":
                lo, hi = x.min(0).values, x.max(0).values
                centre, half = (hi + lo) / 2, ((hi - lo) / 2).clamp_min(self.std_min)
            else:
                centre, half = x.mean(0), x.std(0).clamp_min(self.std_min)
            getattr(self, f"{k}_mean").copy_(centre)
            getattr(self, f"{k}_std").copy_(half)
        return self

    def norm_qpos(self, q: Tensor) -> Tensor:
        return (q - self.qpos_mean) / self.qpos_std

    def norm_action(self, a: Tensor) -> Tensor:
        return (a - self.action_mean) / self.action_std

    def unnorm_action(self, a: Tensor) -> Tensor:
        return a * self.action_std + self.action_mean

    def to_json(self, path: Path) -> None:
        d = {k: v.tolist() for k, v in self.state_dict().items()}
        d["std_min"], d["mode"] = self.std_min, self.mode
        Path(path).write_text(json.dumps(d, indent=1))
