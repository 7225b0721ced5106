"""Relative end-effector actions (UMI's convention) and the gripper speed limit.
For the current end-effector pose T_t (4x4, base frame) the actions are the future poses in the current
end-effector frame, A_k = T_t^-1 T_{t+k}, inverted at execution, so the policy never sees the frame a
demonstration was recorded in; a pose is xyz + the first two rotation columns (the continuous 6-D
representation), 10-D with the gripper (`pose_to_vec` / `vec_to_pose`, numpy or torch). `limit_speed`
(the paper's A.2, smoothing with forward rescaling) makes a chunk of width commands feasible for the
Robotiq 2F-85's 0.1 m/s in advance: a backward pass moves every change early enough to reach later
targets on time, a forward pass from the measured width caps every step at speed_limit * dt; the result
never exceeds the limit and completes every motion it has time for."""

from __future__ import annotations

import sys
from typing import TypeVar

import numpy as np

__all__ = ["relative_actions", "absolute_poses", "pose_to_vec", "vec_to_pose", "limit_speed"]

Array = TypeVar("Array")  # a numpy array or a torch tensor; the result is of the same kind


def _inv(T: np.ndarray) -> np.ndarray:
    R, p = T[..., :3, :3], T[..., :3, 3]
    out = np.zeros_like(T)
    out[..., :3, :3] = np.swapaxes(R, -1, -2)
    out[..., :3, 3] = -np.einsum("...ji,...j->...i", R, p)
    out[..., 3, 3] = 1
    return out


def relative_actions(current: np.ndarray, future: np.ndarray) -> np.ndarray:
    """current (4, 4), future (K, 4, 4) → (K, 4, 4) in the current end-effector frame."""
    return _inv(current)[None] @ future


def absolute_poses(current: np.ndarray, relative: np.ndarray) -> np.ndarray:
    return current[None] @ relative


def _namespace(x: object):
    """torch for a torch tensor (the data module's float32 chunks), numpy for anything else. torch is
    not imported here: a tensor exists only where its maker imported it."""
    torch = sys.modules.get("torch")
    return torch if torch is not None and isinstance(x, torch.Tensor) else np


def pose_to_vec(T: Array) -> Array:
    """(..., 4, 4) → (..., 9): position and the rotation's first two columns (numpy or torch)."""
    xp = _namespace(T)
    return xp.concatenate([T[..., :3, 3], T[..., :3, 0], T[..., :3, 1]], -1)


def vec_to_pose(v: Array) -> Array:
    """Inverse of pose_to_vec, re-orthonormalising the two columns (Gram-Schmidt). A torch tensor is
    computed by torch in its own dtype; anything else as a float64 numpy array."""
    xp = _namespace(v)
    if xp is np:
        v = np.asarray(v, float)
    a, b = v[..., 3:6], v[..., 6:9]
    x = a / xp.linalg.norm(a, axis=-1, keepdims=True)
    b = b - (x * b).sum(-1, keepdims=True) * x
    y = b / xp.linalg.norm(b, axis=-1, keepdims=True)
    z = xp.linalg.cross(x, y)
    T = xp.zeros((*v.shape[:-1], 4, 4), dtype=v.dtype)
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3] = x, y, z, v[..., :3]
    T[..., 3, 3] = 1
    return T


def limit_speed(widths: np.ndarray, current: float, speed_limit: float, dt: float) -> np.ndarray:
    """Feasible jaw widths (m) for a chunk of commanded widths at period dt (see the module doc)."""
    w = np.asarray(widths, float)
    if speed_limit <= 0 or dt <= 0:
        raise ValueError(f"speed_limit and dt must be > 0, got {speed_limit}, {dt}")
    step = speed_limit * dt
    back = w.copy()
    for t in range(len(w) - 2, -1, -1):  # reach later targets: start moving earlier
        back[t] = np.clip(back[t], back[t + 1] - step, back[t + 1] + step)
    out = np.empty_like(w)
    prev = float(current)
    for t in range(len(w)):  # from where the jaw is, never faster than the limit
        prev = out[t] = np.clip(back[t], prev - step, prev + step)
    return out
