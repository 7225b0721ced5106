"""Camera → backbone mapping and image tokens for the policies.
An encoder config names a backbone for the egocentric (wrist) cameras and one for the exocentric camera
(or none: `ego_only`); each camera gets its own instance, matched by position, unless `shared: true`
(ACT's original one ResNet18). A camera's raw trunk features are standardised per channel
(`feature_stats`: `slot`, its own statistics; `pooled`, those of every camera its trunk serves; `none`,
as LeRobot's ACT), then go through the backbone's adapter (→ 512 ch), a shared 1x1 conv to the policy's
hidden size and one DETR-style 2-D sine position embedding; the cameras' token sets are concatenated.
User guide: docs/configs.md (Encoder and backbone options)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import Tensor, nn

from .backbones import ADAPTER_CHANNELS, Backbone, WeightsFileError, instantiate_backbone

__all__ = ["FEATURE_STATS", "FeatureStats", "ImageEncoder", "sine_position_embedding", "build_encoder"]

FEATURE_STATS = ("slot", "pooled", "none")  # encoder.feature_stats (see the module doc)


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


class FeatureStats(nn.Module):
    """Per-channel mean/std of one camera slot's raw trunk features over the training split (fitted by
    vil.training.datamodule; `pool` names the slots fitted together). `forward` standardises with them, or
    passes the features through when `standardise` is false; `mean` is the slot's training mean for
    feature ablation either way. `fitted`: the statistics are this slot's own (false in a policy saved
    before per-slot statistics, for every camera of a shared trunk but the first)."""

    def __init__(self, channels: int, standardise: bool = True, pool: str = ""):
        super().__init__()
        self.standardise, self.pool = bool(standardise), pool
        self.register_buffer("mean", torch.zeros(channels))
        self.register_buffer("std", torch.ones(channels))
        self.register_buffer("fitted", torch.tensor(False))

    def set(self, mean: Tensor, std: Tensor) -> None:
        self.mean.copy_(mean)
        self.std.copy_(std)
        self.fitted.fill_(True)

    def forward(self, feats: Tensor) -> Tensor:
        feats = feats.float()
        if not self.standardise:
            return feats
        return (feats - self.mean[None, :, None, None]) / self.std[None, :, None, None]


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
        feature_stats: str = "slot",
    ):
        super().__init__()
        if feature_stats not in FEATURE_STATS:
            raise ValueError(f"encoder.feature_stats={feature_stats!r}; valid: {list(FEATURE_STATS)}")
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
        self.feature_stats = feature_stats
        key = {c: "shared" if shared else c for c in self.cameras}
        self.stats = nn.ModuleDict(
            {
                c: FeatureStats(
                    self.backbone_for(c).trunk_channels,
                    feature_stats != "none",
                    pool=key[c] if feature_stats == "pooled" else c,
                )  # fmt: skip
                for c in self.cameras
            }
        )
        self.register_load_state_dict_pre_hook(self._per_slot_statistics)
        self.proj = nn.Conv2d(ADAPTER_CHANNELS, hidden, 1)
        self.hidden = hidden
        self._pos_cache: dict[tuple[int, int], Tensor] = {}
        self.ablated: frozenset[str] = frozenset()  # see set_ablation
        self._trunk_hw: dict[tuple, tuple[int, int]] = {}  # (camera, H, W) -> trunk output size

    def _per_slot_statistics(self, _module, state, prefix, *_args) -> None:
        """A state dict saved before per-slot statistics (`backbones.<b>.feat_mean/std`, fitted on the
        first slot a backbone served) → the same numbers in every slot of that backbone, so the policy
        computes what it was trained with; only the first slot's are marked its own (`fitted`)."""
        for b in self.backbones:
            old = f"{prefix}backbones.{b}.feat_"
            if old + "mean" not in state:
                continue
            mean, std = state.pop(old + "mean"), state.pop(old + "std")
            for i, c in enumerate(c for c in self.cameras if (self.shared and b == "shared") or c == b):
                new = f"{prefix}stats.{c}."
                state.setdefault(new + "mean", mean)
                state.setdefault(new + "std", std)
                state.setdefault(new + "fitted", torch.tensor(i == 0))

    def set_ablation(self, slots: Sequence[str]) -> list[str]:
        """Feature ablation (an evaluation probe, never trained with): the frozen trunk features of
        `slots` are replaced by their slot's own per-channel training mean (`FeatureStats.mean`), so
        those cameras carry no information while the policy's token layout stays the same.
        `exocentric` names the exocentric slot. Only frozen trunks have a training mean; a trainable
        trunk drifted from the statistics fitted at its initialisation and is refused, as is a slot
        whose statistics are not its own (a shared trunk saved before per-slot statistics).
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
            if not bool(self.stats[s].fitted):
                raise ValueError(
                    f"cannot ablate camera {s!r}: this policy was saved before per-camera feature "
                    "statistics, and its shared trunk holds the first camera's only (no training mean of "
                    f"{s!r}); retrain it to ablate"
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
        bb, st = self.backbone_for(cam), self.stats[cam]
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
            raw = st.mean[None, :, None, None].expand(x.shape[0], -1, h, w)
        else:
            raw = bb.trunk_forward(inputs[cam]) if k == "image" else inputs[cam]
        f = self.proj(bb.from_trunk(st(raw)))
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
    stats = str(cfg.get("feature_stats") or "slot")  # a run saved before the key: what it trained with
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
        feature_stats=stats,
    )
