"""ACT: the CVAE transformer policy (Zhao et al. 2023), written for per-camera backbones.
Shapes: qpos (B, P), actions (B, K, A), is_pad (B, K), camera inputs {cam: (B, 3, H, W)} or cached trunk
features, with P and A from the dataset's declared spec; training returns masked L1 + kl_weight·KL,
inference uses z = 0 and returns a normalised chunk (B, K, A). The head reads the last decoder layer, so
`n_decoder_layers=1` is what ACT effectively trained (its code stacks 7 layers but reads the first one's
output, which is why LeRobot sets 1) and more is a genuinely deeper decoder. `init`, `decoder_norm` and
`l1_reduction` reproduce LeRobot's ACT (conf/train_recipe/lerobot_act.yaml): Xavier-uniform transformer
weights with N(0, 1) learned embeddings (default: PyTorch's init and N(0, 0.02)), a final LayerNorm
after the decoder, and the L1 mean over every chunk entry, padded ones counting as zero."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .encoder import ImageEncoder

__all__ = ["ACT", "INITS", "L1_REDUCTIONS"]

INITS = ("torch", "lerobot")
L1_REDUCTIONS = ("valid", "all")


def sinusoid_table(n: int, dim: int) -> Tensor:
    pos = torch.arange(n, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    t = torch.zeros(n, dim)
    t[:, 0::2] = torch.sin(pos * div)
    t[:, 1::2] = torch.cos(pos * div)
    return t


class EncoderLayer(nn.Module):
    """Post-norm transformer layer with the position embedding added to queries and keys (DETR)."""

    def __init__(self, d: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ff = nn.Sequential(nn.Linear(d, ff), nn.ReLU(), nn.Dropout(dropout), nn.Linear(ff, d))
        self.n1, self.n2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.d1, self.d2 = nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(self, x: Tensor, pos: Tensor, key_padding_mask: Tensor | None = None) -> Tensor:
        q = x + pos
        a = self.attn(q, q, x, key_padding_mask=key_padding_mask, need_weights=False)[0]
        x = self.n1(x + self.d1(a))
        return self.n2(x + self.d2(self.ff(x)))


class DecoderLayer(nn.Module):
    def __init__(self, d: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ff = nn.Sequential(nn.Linear(d, ff), nn.ReLU(), nn.Dropout(dropout), nn.Linear(ff, d))
        self.n1, self.n2, self.n3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.d1, self.d2, self.d3 = nn.Dropout(dropout), nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(self, x: Tensor, mem: Tensor, qpos: Tensor, mpos: Tensor) -> Tensor:
        q = x + qpos
        x = self.n1(x + self.d1(self.self_attn(q, q, x, need_weights=False)[0]))
        x = self.n2(x + self.d2(self.cross_attn(x + qpos, mem + mpos, mem, need_weights=False)[0]))
        return self.n3(x + self.d3(self.ff(x)))


class ACT(nn.Module):
    name = "act"  # conf/policy/act.yaml's name; its _target_ is this class
    normalizer_mode = "zscore"  # qpos and actions z-scored per dimension over the training set (ACT)

    def __init__(
        self,
        encoder: ImageEncoder,
        state_dim: int,
        action_dim: int,
        chunk_size: int = 100,
        hidden: int = 512,
        ff: int = 3200,
        heads: int = 8,
        n_encoder_layers: int = 4,
        n_decoder_layers: int = 1,
        n_vae_layers: int = 4,
        latent_dim: int = 32,
        dropout: float = 0.1,
        kl_weight: float = 10.0,
        init: str = "torch",
        decoder_norm: bool = False,
        l1_reduction: str = "valid",
    ):
        super().__init__()
        if init not in INITS:
            raise ValueError(f"policy.init={init!r}; valid: {list(INITS)}")
        if l1_reduction not in L1_REDUCTIONS:
            raise ValueError(f"policy.l1_reduction={l1_reduction!r}; valid: {list(L1_REDUCTIONS)}")
        self.l1_reduction = l1_reduction
        self.encoder = encoder
        self.state_dim, self.action_dim, self.chunk_size = state_dim, action_dim, chunk_size
        self.latent_dim, self.kl_weight = latent_dim, kl_weight
        # CVAE encoder over [CLS, qpos, actions]
        self.cls = nn.Parameter(torch.zeros(1, 1, hidden))
        self.vae_qpos = nn.Linear(state_dim, hidden)
        self.vae_action = nn.Linear(action_dim, hidden)
        self.vae_layers = nn.ModuleList(EncoderLayer(hidden, heads, ff, dropout) for _ in range(n_vae_layers))
        self.register_buffer("vae_pos", sinusoid_table(chunk_size + 2, hidden), persistent=False)
        self.latent_head = nn.Linear(hidden, 2 * latent_dim)
        # main transformer
        self.latent_proj = nn.Linear(latent_dim, hidden)
        self.qpos_proj = nn.Linear(state_dim, hidden)
        self.extra_pos = nn.Parameter(torch.zeros(2, hidden))  # learned pos of [latent, qpos]
        self.enc_layers = nn.ModuleList(
            EncoderLayer(hidden, heads, ff, dropout) for _ in range(n_encoder_layers)
        )
        self.dec_layers = nn.ModuleList(
            DecoderLayer(hidden, heads, ff, dropout) for _ in range(n_decoder_layers)
        )
        self.dec_norm = nn.LayerNorm(hidden) if decoder_norm else nn.Identity()
        self.query = nn.Parameter(torch.zeros(chunk_size, hidden))
        self.action_head = nn.Linear(hidden, action_dim)
        std = 1.0 if init == "lerobot" else 0.02  # LeRobot's nn.Embedding: N(0, 1)
        nn.init.normal_(self.query, std=std)
        nn.init.normal_(self.extra_pos, std=std)
        nn.init.normal_(self.cls, std=std)
        if (
            init == "lerobot"
        ):  # LeRobot: Xavier-uniform on the encoder's and decoder's matrices (not the CVAE's)
            for p in [*self.enc_layers.parameters(), *self.dec_layers.parameters()]:
                if p.dim() > 1:
                    nn.init.xavier_uniform_(p)

    def encode_latent(self, qpos: Tensor, actions: Tensor, is_pad: Tensor) -> tuple[Tensor, Tensor]:
        B = qpos.shape[0]
        x = torch.cat([self.cls.expand(B, -1, -1), self.vae_qpos(qpos)[:, None], self.vae_action(actions)], 1)
        pos = self.vae_pos[None, : x.shape[1]]
        mask = torch.cat([torch.zeros(B, 2, dtype=torch.bool, device=x.device), is_pad], 1)
        h = x
        for layer in self.vae_layers:
            h = layer(h, pos, mask)
        stats = self.latent_head(h[:, 0])
        return stats[:, : self.latent_dim], stats[:, self.latent_dim :]

    def decode(self, inputs: dict[str, Tensor], qpos: Tensor, z: Tensor, kind: str) -> Tensor:
        img, img_pos = self.encoder(inputs, kind)  # (B, N, D), (N, D)
        B = qpos.shape[0]
        src = torch.cat([self.latent_proj(z)[:, None], self.qpos_proj(qpos)[:, None], img], 1)
        pos = torch.cat([self.extra_pos, img_pos], 0)[None]
        mem = src
        for layer in self.enc_layers:
            mem = layer(mem, pos)
        q = self.query[None].expand(B, -1, -1)
        x = torch.zeros_like(q)
        for layer in self.dec_layers:
            x = layer(x, mem, q, pos)
        return self.action_head(self.dec_norm(x))

    def forward(self, batch: dict, kind: str = "image") -> dict[str, Tensor]:
        """Training loss on a normalised batch."""
        qpos, actions, is_pad = batch["qpos"], batch["actions"], batch["is_pad"]
        mu, logvar = self.encode_latent(qpos, actions, is_pad)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        pred = self.decode(batch["obs"], qpos, z, kind)
        valid = (~is_pad).unsqueeze(-1).float()
        err = F.l1_loss(pred.float(), actions, reduction="none") * valid
        n = err.numel() if self.l1_reduction == "all" else valid.sum() * self.action_dim
        l1 = err.sum() / n
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(1).mean()
        return {"loss": l1 + self.kl_weight * kl, "l1": l1, "kl": kl}

    @torch.no_grad()
    def predict(self, obs: dict[str, Tensor], qpos: Tensor, kind: str = "image") -> Tensor:
        """Normalised action chunk (B, K, A) with z = 0."""
        z = torch.zeros(qpos.shape[0], self.latent_dim, device=qpos.device)
        return self.decode(obs, qpos, z, kind).float()

    def control_chunk(
        self, obs: dict[str, Tensor], qpos: Tensor, kind: str = "image", generator=None
    ) -> Tensor:
        """One action per control step (B, K, A), normalised: ACT predicts at the control rate."""
        return self.predict(obs, qpos, kind)
