"""Camera → backbone mapping and image tokens for the policies.

An encoder config names a backbone for the egocentric (wrist) cameras and one for the exocentric
camera (or none: `ego_only`). Each camera gets its own backbone instance, matched by position, unless
`shared: true` (ACT's original code ran every camera through one ResNet18). After the per-backbone
adapters (→ 512 ch) a shared 1x1 conv projects to the policy's hidden size and every camera gets the
same DETR-style 2D sine position embedding; camera token sets are concatenated.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import Tensor, nn

from .backbones import ADAPTER_CHANNELS, Backbone, WeightsFileError, instantiate_backbone

__all__ = ["ImageEncoder", "sine_position_embedding", "build_encoder"]


def sine_position_embedding(h: int, w: int, dim: int, temperature: float = 10000.0) -> Tensor:
    """DETR's normalised 2D sine embedding: (h*w, dim), first half y, second half x."""
    npf = dim // 2
    y = torch.arange(1, h + 1, dtype=torch.float32)[:, None].expand(h, w)
    x = torch.arange(1, w + 1, dtype=torch.float32)[None, :].expand(h, w)
    eps, scale = 1e-6, 2 * math.pi
    y = y / (h + eps) * scale
    x = x / (w + eps) * scale
    dim_t = temperature ** (2 * (torch.arange(npf) // 2) / npf)
    px, py = x[..., None] / dim_t, y[..., None] / dim_t
    px = torch.stack((px[..., 0::2].sin(), px[..., 1::2].cos()), dim=-1).flatten(2)
    py = torch.stack((py[..., 0::2].sin(), py[..., 1::2].cos()), dim=-1).flatten(2)
    return torch.cat((py, px), dim=-1).reshape(h * w, dim)


class ImageEncoder(nn.Module):
    """images {cam: (B, 3, H, W)} or trunk features {cam: (B, C, h, w)} → tokens (B, N, hidden), pos (N, hidden)."""

    def __init__(
        self,
        cameras: Sequence[str],
        exocentric: str | None,
        backbones: Mapping[str, Backbone],
        hidden: int,
        shared: bool = False,
        plucker: bool = False,
        image_hw: Sequence[int] | None = None,
    ):
        super().__init__()
        if plucker and (exocentric is None or image_hw is None):
            raise ValueError("plucker conditioning needs an exocentric camera and the image size")
        self.plucker = bool(plucker)
        self.image_hw = tuple(int(v) for v in image_hw) if image_hw is not None else None
        if self.plucker:  # 6 ray channels -> hidden, added to the exocentric tokens (see vil.models.plucker)
            self.plucker_proj = nn.Conv2d(6, hidden, 1)
        self.cameras = list(cameras)
        self.exocentric = exocentric
        self.shared = shared
        self.backbones = nn.ModuleDict(backbones)
        self.proj = nn.Conv2d(ADAPTER_CHANNELS, hidden, 1)
        self.hidden = hidden
        self._pos_cache: dict[tuple[int, int], Tensor] = {}
        self.ablated: frozenset[str] = frozenset()  # see set_ablation
        self._trunk_hw: dict[tuple, tuple[int, int]] = {}  # (camera, H, W) -> trunk output size

    def set_ablation(self, slots: Sequence[str]) -> list[str]:
        """Feature ablation (an evaluation probe, never trained with): the frozen trunk features of
        `slots` are replaced by their per-channel training mean, so those cameras carry no information
        while the policy's token layout stays the same. `exocentric` names the exocentric slot. Only
        frozen trunks have a training mean (`Backbone.feat_mean`, fitted on the training split); a
        trainable trunk drifted from the statistics fitted at its initialisation and is refused.
        Returns the slots, resolved; `set_ablation([])` restores the policy."""
        out = []
        for s in slots:
            s = self.exocentric if s == "exocentric" and self.exocentric else s
            if s not in self.cameras:
                raise ValueError(f"cannot ablate camera {s!r}: the policy's cameras are {self.cameras}")
            if not self.backbone_for(s).freeze:
                raise ValueError(
                    f"cannot ablate camera {s!r}: its backbone is trainable, so the feature statistics "
                    "fitted before training are not its training mean"
                )
            out.append(s)
        self.ablated = frozenset(out)
        return sorted(self.ablated)

    def backbone_for(self, cam: str) -> Backbone:
        return self.backbones["shared" if self.shared else cam]

    def _pos(self, h: int, w: int, device) -> Tensor:
        key = (h, w)
        if key not in self._pos_cache:
            self._pos_cache[key] = sine_position_embedding(h, w, self.hidden)
        return self._pos_cache[key].to(device)

    def _features(self, inputs: Mapping[str, Tensor], kind: str | Mapping[str, str], cam: str) -> Tensor:
        """kind "image": pixels through the whole backbone; "trunk": cached trunk features."""
        bb = self.backbone_for(cam)
        k = kind if isinstance(kind, str) else kind[cam]
        if cam in self.ablated:  # the training mean in place of what the camera sees (no trunk pass)
            x = inputs[cam]
            if k == "image":
                key = (cam, *x.shape[-2:])
                if key not in self._trunk_hw:
                    with torch.no_grad():
                        self._trunk_hw[key] = tuple(bb.trunk_forward(x[:1]).shape[-2:])
                h, w = self._trunk_hw[key]
            else:
                h, w = x.shape[-2:]
            mean = bb.feat_mean[None, :, None, None].expand(x.shape[0], -1, h, w)
            f = self.proj(bb.from_trunk(mean))
        else:
            f = self.proj(bb(inputs[cam]) if k == "image" else bb.from_trunk(inputs[cam]))
        if self.plucker and cam == self.exocentric:
            from .plucker import plucker_grid, pose_key

            if pose_key(cam) not in inputs:
                raise KeyError(f"plucker conditioning: the inputs carry no camera pose {pose_key(cam)!r}")
            H, W = inputs[cam].shape[-2:] if k == "image" else self.image_hw
            f = f + self.plucker_proj(
                plucker_grid(inputs[pose_key(cam)].float(), f.shape[2], f.shape[3], H, W)
            )
        return f

    @property
    def pose_slots(self) -> list[str]:
        """Slots whose camera pose must accompany the images (`<slot>@pose`, see vil.models.plucker)."""
        return [self.exocentric] if self.plucker else []

    def forward(
        self, inputs: Mapping[str, Tensor], kind: str | Mapping[str, str] = "image"
    ) -> tuple[Tensor, Tensor]:
        tokens, pos = [], []
        for cam in self.cameras:
            f = self._features(inputs, kind, cam)  # (B, hidden, h, w)
            B, C, h, w = f.shape
            tokens.append(f.flatten(2).transpose(1, 2))
            pos.append(self._pos(h, w, f.device))
        return torch.cat(tokens, 1), torch.cat(pos, 0)

    def pooled(self, inputs: Mapping[str, Tensor], kind: str | Mapping[str, str] = "image") -> Tensor:
        """(B, n_cameras * hidden): per-camera spatially averaged tokens (FiLM conditioning)."""
        return torch.cat([self._features(inputs, kind, c).mean(dim=(2, 3)) for c in self.cameras], 1)

    def trunk_is_frozen(self, cam: str) -> bool:
        return self.backbone_for(cam).freeze


def _bb(cfg: Mapping[str, Any], crop: Sequence[int] | None = None, side: str = "egocentric") -> Backbone:
    try:
        return instantiate_backbone(cfg, tuple(crop) if crop else None)
    except (WeightsFileError, FileNotFoundError) as e:  # name the config key that chose the file
        raise type(e)(
            f"encoder.{side}.weights={cfg.get('weights')!r} (or the top-level weights= it follows): {e}"
        ) from None


def build_encoder(
    cfg: Mapping[str, Any],
    egocentric: Sequence[str],
    exocentric: str | None,
    hidden: int,
    crop: Sequence[int] | None = None,
    image_hw: Sequence[int] | None = None,
) -> ImageEncoder:
    """cfg: {name, egocentric: backbone cfg, exocentric: backbone cfg | null, shared: bool}.

    `crop` [h, w]: every camera's images centre-cropped before its backbone (Diffusion Policy's setting).
    """
    ego_cfg, exo_cfg = cfg.get("egocentric"), cfg.get("exocentric")
    if not egocentric and not (exo_cfg and exocentric):
        raise ValueError(f"encoder {cfg.get('name')!r} would see no camera")
    if ego_cfg is None:
        raise ValueError(
            f"encoder {cfg.get('name')!r} has no egocentric backbone; the tasks all have wrist cameras"
        )
    use_exo = exo_cfg is not None
    if use_exo and not exocentric:
        raise ValueError(f"encoder {cfg.get('name')!r} needs an exocentric camera but the dataset has none")
    cameras = [*egocentric, *([exocentric] if use_exo else [])]
    shared = bool(cfg.get("shared", False))
    if shared:
        if use_exo and exo_cfg["name"] != ego_cfg["name"]:
            raise ValueError(
                f"encoder {cfg.get('name')!r}: shared=true needs one backbone for every camera, "
                f"got {ego_cfg['name']} and {exo_cfg['name']}"
            )
        if use_exo and exo_cfg.get("weights") != ego_cfg.get("weights"):
            raise ValueError(
                f"encoder {cfg.get('name')!r}: shared=true runs one backbone for every camera, but the "
                f"exocentric weights {exo_cfg.get('weights')!r} differ from the egocentric "
                f"{ego_cfg.get('weights')!r}; set encoder.shared=false to give the exocentric camera its own"
            )
        backbones = {"shared": _bb(ego_cfg, crop, "egocentric")}
    else:
        backbones = {c: _bb(ego_cfg, crop) for c in egocentric}
        if use_exo:
            backbones[exocentric] = _bb(exo_cfg, crop, "exocentric")
    plucker = bool(cfg.get("plucker", False))
    if plucker and not use_exo:
        raise ValueError(f"encoder {cfg.get('name')!r}: plucker conditioning needs an exocentric camera")
    return ImageEncoder(
        cameras,
        exocentric if use_exo else None,
        backbones,
        hidden,
        shared,
        plucker=plucker,
        image_hw=image_hw,
    )
