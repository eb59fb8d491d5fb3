"""Momentum extrapolations of a state: constant speed, straight on (constant velocity) or at the yaw rate of the
last two frames (constant speed and yaw rate). The decision benchmark's control rows: a target they perform is one
the ego's momentum already carries, not one a model was told to do."""

from __future__ import annotations

import torch

from arma.kinematics.ctra import THETA, rollout, wrap_angle


def constant_turn_rate(state: torch.Tensor, yaw_rate: torch.Tensor, steps: int, dt: float) -> torch.Tensor:
    """States [..., S, 4] (x, y, θ, v) of ``steps`` CTRA steps at zero acceleration and ``yaw_rate`` [...] from
    ``state`` [..., 4]."""
    controls = torch.stack((torch.zeros_like(yaw_rate), yaw_rate), -1)  # [..., 2]
    return rollout(state, controls[..., None, :].expand(*yaw_rate.shape, steps, 2).contiguous(), dt)


def momentum_yaw_rate(previous: torch.Tensor, current: torch.Tensor, dt: float) -> torch.Tensor:
    """The yaw rate [...] between two consecutive states [..., 4] (heading difference wrapped to [-π, π))."""
    return wrap_angle(current[..., THETA] - previous[..., THETA]) / dt
