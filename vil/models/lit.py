"""Lightning module around a policy: parameter groups, optimiser and scheduler from config, logging.
Training randomness (ACT's CVAE noise, dropout, DP's noise and timesteps, augmentation) comes from the
global RNGs (torch CPU and CUDA, numpy, random), whose state after each optimiser step is kept, put back
before the next and saved in every checkpoint: the training steps draw one unbroken stream, which
validation or a new loader iterator does not shift and a resumed run continues from the checkpoint's
step. A non-finite loss term stops training (`NonFiniteTrainingError`) before its optimiser step, and a
checkpoint of non-finite weights is never written. User guide: docs/architecture.md (A run folder and
its identity)."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Mapping
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import nn

from vil.models.frozen import fill_frozen, frozen_keys, strip_frozen

__all__ = [
    "FitClock",
    "LitPolicy",
    "NonFiniteTrainingError",
    "all_ranks_finite",
    "param_groups",
    "rng_state",
    "set_rng_state",
]


class NonFiniteTrainingError(RuntimeError):
    """Training produced a NaN/Inf loss term or weights; `step` is the optimiser step it happened at."""

    def __init__(self, message: str, step: int):
        super().__init__(message)
        self.step = step


class FitClock(L.Callback):
    """Training seconds over every attempt of a run. Each checkpoint keeps the seconds trained up to it
    (and how many attempts trained), so a run resumed after a kill still counts what its earlier
    attempts spent up to their last checkpoint; what a killed attempt trained after that checkpoint is
    redone by the next one and counted there."""

    def __init__(self) -> None:
        self.before = 0.0  # seconds the earlier attempts trained, up to the checkpoint resumed from
        self.attempts_before = 0
        self._t0 = time.perf_counter()

    def on_fit_start(self, trainer, pl_module) -> None:
        self._t0 = time.perf_counter()

    def seconds(self) -> float:
        return self.before + time.perf_counter() - self._t0

    @property
    def attempts(self) -> int:
        return self.attempts_before + 1

    def state_dict(self) -> dict[str, Any]:
        return {"seconds": self.seconds(), "attempts": self.attempts}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.before = float(state.get("seconds", 0.0))
        self.attempts_before = int(state.get("attempts", 0))


def rng_state() -> dict[str, Any]:
    """The global RNG states as tensors and plain data (loadable with torch.load(weights_only=True))."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else [],
        "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(gauss)],
        "random": random.getstate(),
    }


def set_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    random.setstate(state["random"])


def param_groups(policy: nn.Module, lr: float, lr_backbone: float) -> list[dict[str, Any]]:
    """Backbones (trainable trunks and their adapters) at `lr_backbone`, everything else at `lr`; a
    trunk whose backbone sets its own `lr` (a fine-tuned pretrained trunk, e.g. ACT's 1e-5) at that."""
    own = {}  # "<camera slot>" -> lr of backbones that set one
    for slot, bb in getattr(getattr(policy, "encoder", None), "backbones", {}).items():
        if getattr(bb, "lr", None) is not None:
            own[slot] = float(bb.lr)
    bb, rest = [], []
    trunks: dict[float, list] = {}
    for name, p in policy.named_parameters():
        if not p.requires_grad:
            continue
        slot = next((s for s in own if f".backbones.{s}.trunk." in f".{name}"), None)
        if slot is not None:
            trunks.setdefault(own[slot], []).append(p)
        else:
            (bb if ".backbones." in f".{name}" else rest).append(p)
    groups = [{"params": rest, "lr": lr, "name": "policy"}]
    if bb:
        groups.append({"params": bb, "lr": lr_backbone, "name": "backbone"})
    for trunk_lr, params in trunks.items():
        groups.append({"params": params, "lr": trunk_lr, "name": f"trunk@{trunk_lr:g}"})
    return groups


class LitPolicy(L.LightningModule):
    def __init__(
        self,
        policy: nn.Module,
        normalizer: nn.Module,
        optimizer: Callable[..., torch.optim.Optimizer],
        lr_backbone: float,
        kinds: Mapping[str, str],
        warmup_steps: int = 0,
        ema_power: float | None = None,
        lr_schedule: str = "constant",
        total_steps: int | None = None,
        augment: Mapping[str, Any] | None = None,
        seed: int = 0,
    ):
        super().__init__()
        from vil.models.augment import ImageAugment

        self.augment = ImageAugment(**dict(augment or {}))
        self.policy, self.normalizer = policy, normalizer
        self.optimizer_factory, self.lr_backbone = optimizer, lr_backbone
        self.kinds, self.warmup_steps = dict(kinds), warmup_steps
        if lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"unknown lr_schedule {lr_schedule!r}; valid: ['constant', 'cosine']")
        if lr_schedule == "cosine" and not total_steps:
            raise ValueError("lr_schedule=cosine needs the run's total number of steps")
        self.lr_schedule, self.total_steps = lr_schedule, total_steps
        self.seed = int(seed)
        self._rng: dict[str, Any] | None = None  # the global RNGs after the last optimiser step
        self.ema = None
        if ema_power is not None:
            # diffusers' EMA with Diffusion Policy's warm-up: decay = 1 - (1 + step)^-power
            from diffusers.training_utils import EMAModel

            self.ema = EMAModel(
                [p for p in policy.parameters() if p.requires_grad],
                power=float(ema_power),
                use_ema_warmup=True,
                inv_gamma=1.0,
                max_value=0.9999,
            )

    def _trainable(self) -> list:
        return [p for p in self.policy.parameters() if p.requires_grad]

    def on_train_start(self):
        # the EMA's shadow copies were made on the CPU (and a resumed checkpoint loads them there):
        # keep them beside the parameters they average, on the training device
        if self.ema is not None:
            self.ema.to(device=self.device)

    def on_train_batch_start(self, batch, batch_idx):
        if self._rng is not None:  # the stream where the last step (or the resumed checkpoint) left it
            set_rng_state(self._rng)

    def optimizer_step(self, *args, **kwargs):
        super().optimizer_step(*args, **kwargs)
        self._rng = rng_state()
        # the EMA follows each optimiser step here, not in on_train_batch_end: callbacks' hooks run
        # before the module's, so a checkpoint written there would hold an EMA one step behind
        if self.ema is not None:
            self.ema.step(self._trainable())

    def on_save_checkpoint(self, checkpoint):
        bad = _non_finite(checkpoint["state_dict"])
        if bad:
            raise NonFiniteTrainingError(
                f"non-finite weights after step {self.global_step} ({len(bad)} tensors, e.g. {bad[:3]}): "
                "not saved; the last checkpoint holds the last finite weights",
                self.global_step,
            )
        if self.ema is not None:
            checkpoint["ema"] = self.ema.state_dict()
        if self._rng is not None:
            checkpoint["rng"] = self._rng
        # frozen trunks are rebuilt from the config on load (vil/models/frozen.py), not stored
        keys = frozen_keys(self.policy, prefix="policy.")
        checkpoint["state_dict"], checkpoint["frozen"] = strip_frozen(checkpoint["state_dict"], keys)

    def on_load_checkpoint(self, checkpoint):
        if self.ema is not None and "ema" in checkpoint:
            self.ema.load_state_dict(checkpoint["ema"])
        self._rng = checkpoint.get("rng")
        keys = frozen_keys(self.policy, prefix="policy.")
        checkpoint["state_dict"] = fill_frozen(
            checkpoint["state_dict"], self.state_dict(), keys, checkpoint.get("frozen")
        )

    def eval_state_dict(self) -> dict:
        """The policy's weights for evaluation: the EMA average where one is kept."""
        if self.ema is None:
            return self.policy.state_dict()
        params = self._trainable()
        self.ema.store(params)
        self.ema.copy_to(params)
        sd = {k: v.clone() for k, v in self.policy.state_dict().items()}
        self.ema.restore(params)
        return sd

    def training_step(self, batch, batch_idx):
        if self.augment.active:
            obs = dict(batch["obs"])
            for s, k in self.kinds.items():
                if k == "image":  # live frames only (augmentation turns the feature cache off)
                    obs[s] = self.augment(obs[s])
            batch = {**batch, "obs": obs}
        out = self.policy(batch, self.kinds)
        terms = {k: v.detach() for k, v in out.items() if torch.is_tensor(v) and v.is_floating_point()}
        reduce = (lambda t: self.trainer.strategy.reduce(t, reduce_op="min")) if self._distributed() else None
        if not all_ranks_finite(terms, reduce):  # one sync
            bad = {k: float(v.float().mean()) for k, v in terms.items() if not bool(torch.isfinite(v).all())}
            where = ""
            if self._distributed():
                where = f" on rank {self.global_rank}" if bad else f" on another rank than {self.global_rank}"
            raise NonFiniteTrainingError(
                f"non-finite loss at step {self.global_step}{where}: {bad} (of terms {sorted(terms)}); "
                "training stopped before this step's update, the last checkpoint holds the last finite weights",
                self.global_step,
            )
        self.log_dict(
            {f"train/{k}": v.detach() for k, v in out.items()},
            prog_bar=True,
            batch_size=len(batch["qpos"]),
            sync_dist=self._distributed(),  # DDP: the mean over every process's share of the batch
        )
        return out["loss"]

    def validation_step(self, batch, batch_idx):
        # L1 of the executed prediction (ACT: z = 0; diffusion: a seeded DDIM sample)
        g = torch.Generator().manual_seed(batch_idx)
        pred = self.policy.control_chunk(batch["obs"], batch["qpos"], self.kinds, generator=g)
        valid = (~batch["is_pad"]).unsqueeze(-1).float()
        l1 = ((pred - batch["actions"]).abs() * valid).sum() / (valid.sum() * pred.shape[-1])
        self.log("val/l1", l1, prog_bar=True, batch_size=len(batch["qpos"]), sync_dist=self._distributed())

    def _distributed(self) -> bool:
        return self._trainer is not None and self.trainer.world_size > 1

    def lr_factor(self, step: int) -> float:
        """Linear warm-up, then constant or cosine decay to zero at `total_steps`."""
        w = self.warmup_steps
        if step < w:
            return (step + 1) / w
        if self.lr_schedule == "constant":
            return 1.0
        frac = min(1.0, (step - w) / max(1, self.total_steps - w))
        return 0.5 * (1.0 + math.cos(math.pi * frac))

    def configure_optimizers(self):
        lr = (
            self.optimizer_factory.keywords.get("lr", 1e-4)
            if hasattr(self.optimizer_factory, "keywords")
            else 1e-4
        )
        opt = self.optimizer_factory(param_groups(self.policy, lr, self.lr_backbone))
        if self.warmup_steps <= 0 and self.lr_schedule == "constant":
            return opt
        sched = torch.optim.lr_scheduler.LambdaLR(opt, self.lr_factor)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


def all_ranks_finite(terms: Mapping[str, torch.Tensor], reduce_min: Callable | None = None) -> bool:
    """Are all loss terms finite on every process? `reduce_min` (DDP: the strategy's all-reduce with
    min) makes every rank answer the same, so all stop together when one sees a NaN; without it the
    others would wait in the next gradient all-reduce for a rank that has stopped."""
    finite = torch.stack([torch.isfinite(v).all() for v in terms.values()]).all().float()
    if reduce_min is not None:
        finite = reduce_min(finite)
    return bool(finite > 0.5)


def _non_finite(state: Mapping[str, Any]) -> list[str]:
    return [
        k
        for k, v in state.items()
        if torch.is_tensor(v) and v.is_floating_point() and not bool(torch.isfinite(v).all())
    ]
