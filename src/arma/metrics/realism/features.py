"""Kinematic features: linear / angular speed and acceleration as central differences, and their validity.

The functions keep their input's dtype and spell out the official operations in the official
order, so float32 inputs give the official (TensorFlow, float32) values bit for bit, bin edges
included (a vehicle at exactly 10 m/s sits on an edge of the speed histogram).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def central_diff(t: Tensor) -> Tensor:
    """(t[i+1] - t[i-1]) / 2 along the last axis, NaN at both ends. [..., T] -> [..., T]."""
    pad = torch.full_like(t[..., :1], float("nan"))
    return torch.cat([pad, (t[..., 2:] - t[..., :-2]) / 2, pad], dim=-1)


def central_and(valid: Tensor) -> Tensor:
    """valid[i-1] & valid[i+1] along the last axis, False at both ends. bool [..., T] -> [..., T]."""
    pad = torch.zeros_like(valid[..., :1])
    return torch.cat([pad, valid[..., 2:] & valid[..., :-2], pad], dim=-1)


def wrap_angle(angle: Tensor) -> Tensor:
    """Angles into [-pi, pi) (floor modulo, as the official code)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def linear_speed(x: Tensor, y: Tensor, z: Tensor, dt: float) -> Tensor:
    """3D speed [..., T] from positions [..., T] (NaN at the first and last step)."""
    dx, dy, dz = central_diff(x), central_diff(y), central_diff(z)
    squared = dx * dx + dy * dy + dz * dz
    # torch's float32 sqrt is not always correctly rounded; the float64 one rounded back is.
    return torch.sqrt(squared.double()).to(x.dtype) / dt


def kinematic_features(x: Tensor, y: Tensor, z: Tensor, heading: Tensor, dt: float) -> dict[str, Tensor]:
    """Linear speed / acceleration and angular speed / acceleration, each [..., T] from poses [..., T].

    Headings are differenced over two steps and wrapped at twice the one-step delta, so a
    one-step turn of up to pi/2 is measured correctly (as the official code does).
    """
    speed = linear_speed(x, y, z, dt)
    dh_step = wrap_angle(central_diff(heading) * 2) / 2
    d2h_step = wrap_angle(central_diff(dh_step) * 2) / 2
    return {
        "linear_speed": speed,
        "linear_acceleration": central_diff(speed) / dt,
        "angular_speed": dh_step / dt,
        "angular_acceleration": d2h_step / (dt**2),
    }


def kinematic_validity(valid: Tensor) -> tuple[Tensor, Tensor]:
    """Validity of speeds (both neighbours valid) and of accelerations (applied twice). bool [..., T] each."""
    speed_valid = central_and(valid)
    return speed_valid, central_and(speed_valid)
