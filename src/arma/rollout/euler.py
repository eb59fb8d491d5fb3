"""A stand-in integrator for tests and benchmarks: token -> (acc, yaw_rate) table, one Euler step."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from arma.models.batch import STATE_HEADING, STATE_SPEED, STATE_X, STATE_Y


def control_table(n_acc: int, n_yaw: int, acc_max: float, yaw_max: float) -> Tensor:
    """[n_acc * n_yaw, 2] (acc, yaw_rate) of a uniform joint grid, acc-major."""
    acc = torch.linspace(-acc_max, acc_max, n_acc)
    yaw = torch.linspace(-yaw_max, yaw_max, n_yaw)
    return torch.cartesian_prod(acc, yaw)


def euler_step_fn(table: Tensor, dt: float) -> Callable[[Tensor, Tensor], Tensor]:
    """``step_fn(state [..., 4], token [...]) -> next state [..., 4]`` integrating table[token] with Euler."""

    def step(state: Tensor, token: Tensor) -> Tensor:
        control = table.to(state)[token.clamp_min(0)]  # [..., 2]
        x, y, heading, speed = (state[..., i] for i in (STATE_X, STATE_Y, STATE_HEADING, STATE_SPEED))
        return torch.stack((x + speed * heading.cos() * dt, y + speed * heading.sin() * dt,
                            heading + control[..., 1] * dt, (speed + control[..., 0] * dt).clamp_min(0.0)), dim=-1)

    return step
