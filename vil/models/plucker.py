"""Camera-pose conditioning (robustness mechanism `plucker`): per-pixel Plücker rays.
A camera is a 13-vector per sample: position (3), camera-to-world rotation (9, row-major; MuJoCo's
convention: it looks along -z, +y up, +x right) and vertical field of view (deg). `plucker_grid` gives,
for every cell of an (h, w) feature map of an (H, W) image, the ray through the cell's centre as 6
channels, direction d (unit, world frame) and moment m = o x d; the encoder adds a learned 1x1
projection of them to the camera's tokens, which equals concatenating them before the linear token
projection ("Do You Know Where Your Camera Is?", at token level). Simulation knows every pose; a real
rig needs the exocentric camera's intrinsics and its pose in the robot base frame, re-measured whenever
the camera moves. User guide: docs/configs.md (`mechanism`)."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

__all__ = ["POSE_DIM", "plucker_grid", "pose_vector", "pose_key"]

POSE_DIM = 13


def pose_key(slot: str) -> str:
    """The observation key carrying a slot's camera pose."""
    return f"{slot}@pose"


def pose_vector(position, rotation, fovy: float) -> np.ndarray:
    return np.concatenate([np.asarray(position, np.float32).reshape(3), np.asarray(rotation, np.float32).reshape(9),
                           [np.float32(fovy)]]).astype(np.float32)  # fmt: skip


def plucker_grid(pose: Tensor, h: int, w: int, H: int, W: int) -> Tensor:
    """(B, 13) poses → (B, 6, h, w) Plücker rays of the feature cells' centres (float32, also under
    autocast: the quick preset trains in bf16-mixed, and rays are geometry, not activations)."""
    with torch.autocast(device_type=pose.device.type, enabled=False):
        return _plucker_grid(pose if pose.dtype == torch.float64 else pose.float(), h, w, H, W)


def _plucker_grid(pose: Tensor, h: int, w: int, H: int, W: int) -> Tensor:
    B = pose.shape[0]
    o, R, fovy = pose[:, :3], pose[:, 3:12].reshape(B, 3, 3), pose[:, 12]
    f = (H / 2) / torch.tan(fovy * math.pi / 360)  # (B,) focal length in pixels
    u = (torch.arange(w, dtype=pose.dtype, device=pose.device) + 0.5) * (W / w) - W / 2
    v = (torch.arange(h, dtype=pose.dtype, device=pose.device) + 0.5) * (H / h) - H / 2
    vv, uu = torch.meshgrid(v, u, indexing="ij")  # (h, w)
    d_cam = torch.stack(
        [
            uu[None] / f[:, None, None],
            -vv[None] / f[:, None, None],
            -torch.ones(B, h, w, dtype=pose.dtype, device=pose.device),
        ],
        dim=-1,
    )  # (B, h, w, 3)
    d = torch.einsum("bij,bhwj->bhwi", R, d_cam)
    d = d / d.norm(dim=-1, keepdim=True)
    m = torch.cross(o[:, None, None, :].expand_as(d), d, dim=-1)
    return torch.cat([d, m], -1).permute(0, 3, 1, 2).contiguous()
