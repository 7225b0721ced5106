"""Training-time image augmentation (robustness mechanism `augment`).
`ImageAugment(shift_px, color_jitter)` draws afresh per sample on (B, 3, H, W) images in [0, 1]: a
random shift (DrQ: replicate-pad by `shift_px`, crop back at a random offset) and colour jitter
(brightness, contrast and saturation factors uniform in [1 - s, 1 + s]). It applies only to live image
slots in training, never at evaluation nor to cached features (augmentation turns the feature cache
off). User guide: docs/configs.md (`mechanism`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["ImageAugment"]


class ImageAugment:
    def __init__(self, shift_px: int = 0, color_jitter: float = 0.0):
        if shift_px < 0 or not 0 <= color_jitter < 1:
            raise ValueError(
                f"augment: need shift_px >= 0 and 0 <= color_jitter < 1, got {shift_px}, {color_jitter}"
            )
        self.shift, self.jitter = int(shift_px), float(color_jitter)

    @property
    def active(self) -> bool:
        return self.shift > 0 or self.jitter > 0

    def describe(self) -> dict:
        return {"shift_px": self.shift, "color_jitter": self.jitter}

    def __call__(self, x: Tensor, generator: torch.Generator | None = None) -> Tensor:
        B, _, H, W = x.shape
        if self.shift > 0:
            p = self.shift
            padded = F.pad(x, (p, p, p, p), mode="replicate")
            dx = torch.randint(0, 2 * p + 1, (B,), generator=generator)
            dy = torch.randint(0, 2 * p + 1, (B,), generator=generator)
            rows = (dy[:, None] + torch.arange(H)[None]).to(x.device)  # (B, H)
            cols = (dx[:, None] + torch.arange(W)[None]).to(x.device)  # (B, W)
            b = torch.arange(B, device=x.device)[:, None, None]
            x = padded.permute(0, 2, 3, 1)[b, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)
        if self.jitter > 0:
            s = self.jitter

            def factor():
                return (1 + (torch.rand(B, 1, 1, 1, generator=generator) * 2 - 1) * s).to(x)

            x = x * factor()  # brightness
            mean = x.mean(dim=(1, 2, 3), keepdim=True)
            x = (x - mean) * factor() + mean  # contrast
            grey = (x * torch.tensor([0.299, 0.587, 0.114], device=x.device).view(1, 3, 1, 1)).sum(
                1, keepdim=True
            )
            x = (x - grey) * factor() + grey  # saturation
            x = x.clamp(0, 1)
        return x.contiguous()


def is_active(augment: Mapping[str, Any] | None) -> bool:
    """Does a policy's `augment` change any frame (then the frozen-feature cache is off)?"""
    a = augment or {}
    return bool(a.get("shift_px", 0)) or bool(a.get("color_jitter", 0))
