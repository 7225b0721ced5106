"""Image backbones with one contract: images (B, 3, H, W) in [0, 1] → feature map (B, 512, h, w).

Each backbone = a frozen-or-trainable trunk (ImageNet-normalised input) + its adapter to 512 channels,
as the authors wire them (the VIL authors' code); a shared 1x1 conv 512 → hidden and the sine position
embedding come after, in the encoder. Trunk outputs can be cached (`trunk_forward`) when the trunk is
frozen; the adapter always trains.

| name      | trunk output                         | adapter                                  | input handling          |
|-----------|--------------------------------------|------------------------------------------|-------------------------|
| resnet18  | layer4, 512 ch, stride 32            | identity                                 | any size                |
| resnet50  | layer4, 2048 ch, stride 32           | 1x1 conv 2048 → 512                      | any size                |
| swin_t    | `features` before the final norm, 768 ch, stride 32 | 1x1 conv 768 → 512        | any size (padded to windows internally) |
| vit_s     | DINOv2 ViT-S/14 patch tokens, 384 ch, 16x16 | 3x3 s2 conv 384 → 512 + ReLU, adaptive avg-pool 7x7 | resized to 224x224 |

Weights: `null` (random init, seeded by `init_seed`), `imagenet` (torchvision weight enums / timm's
DINOv2 name), or a local file (a state dict of the trunk). Without internet the error says which file
to download and where to put it.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["Backbone", "build_backbone", "BACKBONES", "FrozenBatchNorm2d"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
ADAPTER_CHANNELS = 512


class FrozenBatchNorm2d(nn.Module):
    """BatchNorm with fixed statistics and affine parameters (DETR / ACT)."""

    def __init__(self, n: int):
        super().__init__()
        for name, init in (
            ("weight", torch.ones),
            ("bias", torch.zeros),
            ("running_mean", torch.zeros),
            ("running_var", torch.ones),
        ):
            self.register_buffer(name, init(n))

    def forward(self, x: Tensor) -> Tensor:
        scale = self.weight * (self.running_var + 1e-5).rsqrt()
        bias = self.bias - self.running_mean * scale
        return x * scale[None, :, None, None] + bias[None, :, None, None]

    @staticmethod
    def convert(module: nn.Module) -> nn.Module:
        for name, child in module.named_children():
            if isinstance(child, nn.BatchNorm2d):
                fb = FrozenBatchNorm2d(child.num_features)
                fb.weight.copy_(child.weight.detach())
                fb.bias.copy_(child.bias.detach())
                fb.running_mean.copy_(child.running_mean)
                fb.running_var.copy_(child.running_var)
                setattr(module, name, fb)
            else:
                FrozenBatchNorm2d.convert(child)
        return module


def centre_crop(images: Tensor, size: tuple[int, int]) -> Tensor:
    """Centre crop to the aspect ratio of `size` (h, w), then resize down to `size`; never upsamples.

    Diffusion Policy's 224x224 centre crop: 480x640 → the central 480x480 → 224x224; at the quick
    preset's 96x128 the same setting keeps the central 96x96 at its own resolution.
    """
    H, W = images.shape[-2:]
    th, tw = size
    scale = min(H / th, W / tw)  # the largest region of the target aspect ratio that fits
    ch, cw = min(H, round(th * scale)), min(W, round(tw * scale))
    y, x = (H - ch) // 2, (W - cw) // 2
    images = images[..., y : y + ch, x : x + cw]
    if ch > th:
        images = F.interpolate(images, size=(th, tw), mode="bilinear", align_corners=False, antialias=True)
    return images


def _missing_weights(name: str, what: str, where: str) -> RuntimeError:
    return RuntimeError(
        f"backbone {name!r}: pretrained weights could not be loaded ({what}). This machine may have no "
        f"internet. Download them and pass them as a file, encoder.<egocentric|exocentric>.weights=<file>, "
        f"or as a folder of <backbone name>.pth files for every backbone, weights=<folder>; weights=random "
        f"trains from random init. Expected file: {where}"
    )


class Backbone(nn.Module):
    """Trunk + adapter. `forward(images)` → (B, 512, h, w); `trunk_forward` → what the cache stores."""

    name: str = "?"
    trunk_channels: int = 512
    fixed_input: tuple[int, int] | None = None  # resize to this before the trunk

    def __init__(
        self,
        weights: str | None = None,
        freeze: bool = True,
        init_seed: int = 0,
        crop: tuple[int, int] | None = None,
    ):
        super().__init__()
        self.weights, self.freeze, self.init_seed = weights, freeze, init_seed
        self.crop = tuple(int(v) for v in crop) if crop else None  # centre crop (see centre_crop)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(init_seed)  # random init independent of the training seed
            self.trunk = self.build_trunk(weights)
            self.adapter = self.build_adapter()
        if freeze:
            self.trunk.requires_grad_(False)
            self.trunk.eval()
        # per-channel standardisation of trunk features (fitted on the training split; identity by
        # default). Random-init trunks have arbitrary feature scales: this keeps the adapter's input sane.
        self.register_buffer("feat_mean", torch.zeros(self.trunk_channels))
        self.register_buffer("feat_std", torch.ones(self.trunk_channels))

    # -- to implement
    def build_trunk(self, weights: str | None) -> nn.Module:
        raise NotImplementedError

    def build_adapter(self) -> nn.Module:
        return nn.Identity()

    def trunk_features(self, x: Tensor) -> Tensor:
        return self.trunk(x)

    # -- shared
    def train(self, mode: bool = True) -> Backbone:
        super().train(mode)
        if self.freeze:
            self.trunk.eval()  # frozen trunks never update statistics or use dropout
        return self

    def preprocess(self, images: Tensor) -> Tensor:
        if self.crop is not None:
            images = centre_crop(images, self.crop)
        if self.fixed_input is not None and tuple(images.shape[-2:]) != self.fixed_input:
            images = F.interpolate(images, size=self.fixed_input, mode="bilinear", align_corners=False)
        return (images - self.mean) / self.std

    def trunk_forward(self, images: Tensor) -> Tensor:
        """(B, 3, H, W) in [0, 1] → raw trunk features (B, C, h, w) (no standardisation)."""
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze):
            return self.trunk_features(self.preprocess(images))

    def from_trunk(self, feats: Tensor) -> Tensor:
        """Raw trunk features (from `trunk_forward` or the cache) → adapter output (B, 512, h, w)."""
        feats = (feats.float() - self.feat_mean[None, :, None, None]) / self.feat_std[None, :, None, None]
        return self.adapter(feats)

    def forward(self, images: Tensor) -> Tensor:
        return self.from_trunk(self.trunk_forward(images))

    def output_hw(self, height: int, width: int) -> tuple[int, int]:
        with torch.no_grad():
            return tuple(self.forward(torch.zeros(1, 3, height, width)).shape[-2:])

    def _torchvision(self, arch: str, weights: str | None) -> nn.Module:
        """A torchvision model: ImageNet weights through its weight enum, a local file, or random init."""
        import torchvision

        fn = getattr(torchvision.models, arch)
        if weights == "imagenet":
            enum = torchvision.models.get_model_weights(arch).IMAGENET1K_V1
            try:
                return fn(weights=enum)
            except Exception as e:
                where = f"{torch.hub.get_dir()}/checkpoints/{Path(enum.url).name} (from {enum.url})"
                raise _missing_weights(self.name, str(e), where) from e
        net = fn(weights=None)
        if weights:
            self._load_file(net, weights)
        return net

    def _load_file(self, module: nn.Module, path: str) -> None:
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"backbone {self.name!r}: weights file {p} does not exist")
        if p.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(p)
        else:
            state = torch.load(p, map_location="cpu", weights_only=True)
        if isinstance(state, dict) and "state_dict" in state:
            state = state["state_dict"]
        missing, unexpected = module.load_state_dict(state, strict=False)
        if len(missing) > 0.5 * len(module.state_dict()):
            raise ValueError(
                f"backbone {self.name!r}: {p} matches few trunk parameters (missing {missing[:5]}...)"
            )


class ResNet(Backbone):
    arch = "resnet18"

    def build_trunk(self, weights):
        net = self._torchvision(self.arch, weights)
        FrozenBatchNorm2d.convert(net)
        return nn.Sequential(*(list(net.children())[:-2]))  # up to layer4


class ResNet18(ResNet):
    name, arch, trunk_channels = "resnet18", "resnet18", 512


class ResNet50(ResNet):
    name, arch, trunk_channels = "resnet50", "resnet50", 2048

    def build_adapter(self):
        return nn.Conv2d(2048, ADAPTER_CHANNELS, 1)


class SwinT(Backbone):
    name, trunk_channels = "swin_t", 768

    def build_trunk(self, weights):
        return self._torchvision("swin_t", weights).features  # NHWC, before the final norm

    def trunk_features(self, x):
        return self.trunk(x).permute(0, 3, 1, 2)

    def build_adapter(self):
        return nn.Conv2d(768, ADAPTER_CHANNELS, 1)


class ViTS(Backbone):
    """DINOv2 ViT-S/14 at 224x224 → 16x16x384 patch tokens (the authors' "ViT-S")."""

    name, trunk_channels, fixed_input = "vit_s", 384, (224, 224)
    timm_name = "vit_small_patch14_dinov2.lvd142m"

    def build_trunk(self, weights):
        try:
            import timm
        except ImportError as e:  # pragma: no cover
            raise ImportError("backbone vit_s needs timm: pip install timm") from e
        kw = dict(img_size=224, num_classes=0)
        if weights == "imagenet":
            try:
                return timm.create_model(self.timm_name, pretrained=True, **kw)
            except Exception as e:
                raise _missing_weights(
                    self.name,
                    str(e),
                    f"the Hugging Face hub file of timm/{self.timm_name} "
                    "(model.safetensors); pass it as backbone.weights=<file>",
                ) from e
        net = timm.create_model(self.timm_name.split(".")[0], pretrained=False, **kw)
        if weights:
            self._load_file(net, weights)
        return net

    def trunk_features(self, x):
        tok = self.trunk.forward_features(x)[:, self.trunk.num_prefix_tokens :]  # drop CLS (+ registers)
        B, N, C = tok.shape
        s = int(math.isqrt(N))
        return tok.transpose(1, 2).reshape(B, C, s, s)

    def build_adapter(self):
        return nn.Sequential(
            nn.Conv2d(384, ADAPTER_CHANNELS, 3, stride=2, padding=1), nn.ReLU(), nn.AdaptiveAvgPool2d(7)
        )


BACKBONES: dict[str, type[Backbone]] = {c.name: c for c in (ResNet18, ResNet50, SwinT, ViTS)}


WEIGHT_SUFFIXES = (".pth", ".pt", ".safetensors")


def weights_in_folder(folder: Path, name: str) -> Path:
    """`<folder>/<name>.pth` (or .pt / .safetensors): one backbone's file in a folder of weights."""
    for suffix in WEIGHT_SUFFIXES:
        if (folder / f"{name}{suffix}").is_file():
            return folder / f"{name}{suffix}"
    have = sorted(p.name for p in folder.iterdir() if p.suffix in WEIGHT_SUFFIXES)
    raise FileNotFoundError(
        f"backbone {name!r}: weights folder {folder} has no {name}{{{','.join(WEIGHT_SUFFIXES)}}}; it holds {have}"
    )


def build_backbone(
    name: str,
    weights: str | None = None,
    freeze: bool = True,
    init_seed: int = 0,
    crop: tuple[int, int] | None = None,
) -> Backbone:
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r}; valid backbones: {sorted(BACKBONES)}")
    if weights in ("none", "null", "random", ""):
        weights = None
    elif weights and Path(weights).is_dir():  # a folder of weights (the `weights=<folder>` switch)
        weights = str(weights_in_folder(Path(weights), name))
    if crop is not None and (len(crop) != 2 or min(crop) <= 0):
        raise ValueError(f"crop must be [height, width] with positive sizes, got {crop!r}")
    return BACKBONES[name](weights=weights, freeze=freeze, init_seed=init_seed, crop=crop)
