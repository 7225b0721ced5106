"""Diffusion Policy (Chi et al. 2023): a 1-D convolutional U-Net over the action sequence.
The U-Net is conditioned by FiLM on pooled image features (any encoder of vil.models.encoder) and
proprioception; it trains on DDPM's noise-prediction loss and infers with DDIM in `inference_steps` (16,
the authors') from seeded noise (diffusers' schedulers). Actions are min-max normalised to [-1, 1] (the
normaliser's "minmax" mode); the horizon (16) is taken every `action_stride` (3) control steps, so a
chunk spans 48 and `control_chunk` interpolates it back to one action per control step. Shapes: qpos (B,
P), actions (B, K = horizon * stride, A) at control rate, is_pad (B, K). The run folder's policy.pt
holds the EMA weights (diffusers' EMAModel) for evaluation."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .encoder import ImageEncoder

__all__ = ["DiffusionPolicy", "ConditionalUnet1D"]

Generators = torch.Generator | Sequence[torch.Generator] | None


class SinusoidalEmbedding(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: Tensor) -> Tensor:
        half = self.dim // 2
        f = torch.exp(torch.arange(half, device=t.device) * -(math.log(10000.0) / (half - 1)))
        x = t.float()[:, None] * f[None]
        return torch.cat([x.sin(), x.cos()], -1)


class ConvBlock(nn.Sequential):
    def __init__(self, cin: int, cout: int, k: int, groups: int):
        super().__init__(nn.Conv1d(cin, cout, k, padding=k // 2), nn.GroupNorm(groups, cout), nn.Mish())


class ResBlock(nn.Module):
    """Two conv blocks; FiLM (per-channel scale and bias from the condition) between them."""

    def __init__(self, cin: int, cout: int, cond: int, k: int, groups: int):
        super().__init__()
        self.b1, self.b2 = ConvBlock(cin, cout, k, groups), ConvBlock(cout, cout, k, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond, 2 * cout))
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: Tensor, c: Tensor) -> Tensor:
        h = self.b1(x)
        scale, bias = self.film(c).unsqueeze(-1).chunk(2, dim=1)
        return self.b2(h * scale + bias) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    def __init__(
        self,
        action_dim: int,
        cond_dim: int,
        dims=(256, 512, 1024),
        step_dim: int = 128,
        k: int = 5,
        groups: int = 8,
    ):
        super().__init__()
        self.step = nn.Sequential(
            SinusoidalEmbedding(step_dim),
            nn.Linear(step_dim, 4 * step_dim),
            nn.Mish(),
            nn.Linear(4 * step_dim, step_dim),
        )
        c = step_dim + cond_dim
        chans = [action_dim, *dims]
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(zip(chans[:-1], chans[1:], strict=True)):
            last = i == len(dims) - 1
            self.down.append(
                nn.ModuleList(
                    [
                        ResBlock(a, b, c, k, groups),
                        ResBlock(b, b, c, k, groups),
                        nn.Conv1d(b, b, 3, 2, 1) if not last else nn.Identity(),
                    ]
                )
            )
        self.mid = nn.ModuleList(
            [ResBlock(dims[-1], dims[-1], c, k, groups), ResBlock(dims[-1], dims[-1], c, k, groups)]
        )
        self.up = nn.ModuleList()
        rev = list(reversed(dims))
        for a, b in zip(rev[:-1], rev[1:], strict=True):
            self.up.append(
                nn.ModuleList(
                    [
                        ResBlock(2 * a, b, c, k, groups),
                        ResBlock(b, b, c, k, groups),
                        nn.ConvTranspose1d(b, b, 4, 2, 1),
                    ]
                )
            )
        self.out = nn.Sequential(ConvBlock(dims[0], dims[0], k, groups), nn.Conv1d(dims[0], action_dim, 1))

    def forward(self, x: Tensor, t: Tensor, cond: Tensor) -> Tensor:
        """x (B, H, A) noisy actions, t (B,) diffusion steps, cond (B, cond_dim) → (B, H, A)."""
        c = torch.cat([self.step(t), cond], -1)
        h = x.transpose(1, 2)
        skips = []
        for r1, r2, down in self.down:
            h = r2(r1(h, c), c)
            skips.append(h)
            h = down(h)
        for r in self.mid:
            h = r(h, c)
        for r1, r2, up in self.up:
            h = torch.cat([h, skips.pop()], 1)
            h = up(r2(r1(h, c), c))
        return self.out(h).transpose(1, 2)


class DiffusionPolicy(nn.Module):
    name = "diffusion"  # conf/policy/diffusion.yaml's name; its _target_ is this class
    normalizer_mode = "minmax"  # qpos and actions scaled to [-1, 1] (Diffusion Policy's normaliser)
    ddim_eta = 0.0  # DDIM's stochasticity (0: deterministic given the initial noise, the authors' setting)

    def __init__(
        self,
        encoder: ImageEncoder,
        state_dim: int,
        action_dim: int,
        horizon: int = 16,
        action_stride: int = 3,
        down_dims=(256, 512, 1024),
        train_steps: int = 100,
        inference_steps: int = 16,
        beta_schedule: str = "squaredcos_cap_v2",
    ):
        super().__init__()
        from diffusers import DDIMScheduler, DDPMScheduler

        if horizon % (2 ** (len(down_dims) - 1)):
            raise ValueError(
                f"horizon {horizon} must be divisible by 2^{len(down_dims) - 1} (the U-Net's downsamplings)"
            )
        self.encoder = encoder
        self.state_dim, self.action_dim = state_dim, action_dim
        self.horizon, self.stride = horizon, action_stride
        self.chunk_size = horizon * action_stride  # control steps a chunk spans (what the data module serves)
        cond = encoder.hidden * len(encoder.cameras) + state_dim
        self.unet = ConditionalUnet1D(action_dim, cond, tuple(down_dims))
        kw = dict(
            num_train_timesteps=train_steps,
            beta_schedule=beta_schedule,
            clip_sample=True,
            prediction_type="epsilon",
        )
        self.train_sched = DDPMScheduler(**kw)
        self.infer_sched = DDIMScheduler(**kw)
        self.inference_steps = inference_steps

    def _cond(self, obs, qpos, kind) -> Tensor:
        return torch.cat([self.encoder.pooled(obs, kind), qpos], -1)

    def forward(self, batch: dict, kind="image") -> dict[str, Tensor]:
        a = batch["actions"][:, :: self.stride]  # (B, H, A)
        pad = batch["is_pad"][:, :: self.stride]
        cond = self._cond(batch["obs"], batch["qpos"], kind)
        noise = torch.randn_like(a)
        t = torch.randint(0, self.train_sched.config.num_train_timesteps, (a.shape[0],), device=a.device)
        noisy = self.train_sched.add_noise(a, noise, t)
        pred = self.unet(noisy, t, cond)
        valid = (~pad).unsqueeze(-1).float()
        mse = ((pred.float() - noise) ** 2 * valid).sum() / (valid.sum() * self.action_dim)
        return {"loss": mse, "mse": mse}

    @staticmethod
    def _noise(shape, generator: Generators, device) -> Tensor:
        """Standard normal noise of `shape` (B, ...), drawn on the CPU (so that CPU and GPU runs see the
        same noise). `generator`: one generator for the whole batch, or a sequence of B, row i drawn
        from generator i (a row's noise is then that of a batch-1 draw from its own generator, whatever
        the rest of the batch: the batched evaluator's per-episode generators)."""
        if generator is None or isinstance(generator, torch.Generator):
            return torch.randn(*shape, generator=generator).to(device)
        gens = list(generator)
        if len(gens) != shape[0]:
            raise ValueError(f"{len(gens)} generators for a batch of {shape[0]}")
        return torch.cat([torch.randn(1, *shape[1:], generator=g) for g in gens]).to(device)

    @torch.no_grad()
    def predict(self, obs, qpos: Tensor, kind="image", generator: Generators = None) -> Tensor:
        """Denoised normalised actions (B, H, A) at the strided times t, t+stride, ...

        `generator`: a `torch.Generator` for the batch or one per batch row (see `_noise`). It seeds
        the initial noise; DDIM with eta = 0 draws nothing else (diffusers' `DDIMScheduler.step` uses
        its generator only for eta > 0, whose per-step noise is then drawn here the same way)."""
        cond = self._cond(obs, qpos, kind)
        shape = (qpos.shape[0], self.horizon, self.action_dim)
        x = self._noise(shape, generator, qpos.device)
        self.infer_sched.set_timesteps(self.inference_steps)
        for t in self.infer_sched.timesteps:
            eps = self.unet(x, t.expand(x.shape[0]).to(x.device), cond)
            kw = {}
            if self.ddim_eta > 0:
                kw = {"eta": self.ddim_eta, "variance_noise": self._noise(shape, generator, x.device)}
            x = self.infer_sched.step(eps, t, x, **kw).prev_sample
        return x.float()

    @torch.no_grad()
    def control_chunk(self, obs, qpos: Tensor, kind="image", generator: Generators = None) -> Tensor:
        """(B, horizon * stride, A): the strided prediction linearly interpolated to every control step."""
        x = self.predict(obs, qpos, kind, generator)
        return F.interpolate(
            x.transpose(1, 2), scale_factor=self.stride, mode="linear", align_corners=False
        ).transpose(1, 2)
