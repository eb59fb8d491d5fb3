"""Displacement errors of sampled futures, and the constant-velocity future they are compared against."""

from __future__ import annotations

import torch
from torch import Tensor


def min_ade(pred: Tensor, target: Tensor, valid: Tensor) -> Tensor:
    """Per agent, the smallest mean displacement over valid frames among R samples.

    pred [R, N, F, 2], target [N, F, 2], valid [N, F] bool -> [N] (NaN for an agent with no valid frame).
    """
    dist = (pred - target[None]).norm(dim=-1)  # [R, N, F]
    frames = valid.sum(dim=-1)  # [N]
    ade = (dist * valid[None]).sum(dim=-1) / frames.clamp_min(1)  # [R, N]
    return torch.where(frames > 0, ade.min(dim=0).values, torch.full_like(frames, float("nan"), dtype=pred.dtype))


def constant_velocity(position: Tensor, velocity: Tensor, frames: int, dt: float) -> Tensor:
    """Positions of frames 1..F after the current one at constant velocity. position, velocity [N, 2] -> [N, F, 2]."""
    steps = torch.arange(1, frames + 1, dtype=position.dtype, device=position.device) * dt  # [F]
    return position[:, None, :] + velocity[:, None, :] * steps[None, :, None]
