"""CTRA kinematics: exact one-step integration of (x, y, θ, v) under constant (a, ω).

State channels ``[..., 4]`` are (x, y, θ, v); control channels ``[..., 2]`` are
(acceleration a in m/s², yaw rate ω in rad/s). Over one step of length dt

    θ(t) = θ + ω t,   v(t) = max(v + a t, 0),   p(t) = p + ∫ v(s) (cos θ(s), sin θ(s)) ds.

Speed convention: speed is a non-negative magnitude (no reversing). When braking
would make it negative, the agent stops at t_stop = v / (-a) and its position
stays put for the rest of the step; the yaw rate keeps acting, so a stopped
agent may turn on the spot. The position integral uses the moments
``∫_0^1 s^m cos(φ s) ds`` and ``∫_0^1 s^m sin(φ s) ds`` (φ = ω τ), evaluated
by a Taylor series near φ = 0 and in closed form elsewhere, selected with
``torch.where`` so that values and gradients are finite at ω = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

# Channels of a state [..., 4] and of a control [..., 2].
X, Y, THETA, V = range(4)
ACC, YAW = range(2)
STATE_DIM = 4
CONTROL_DIM = 2

# |φ| below which the moments come from their Taylor series (truncation error < 1e-12 there).
SERIES_PHI = 0.5
_SERIES_TERMS = 6
_MAX_MOMENT = 2  # moments m = 0, 1, 2 (m = 2 only for the Jacobian)


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Angle wrapped to [-π, π)."""
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


def _series_coefficients() -> torch.Tensor:
    """Taylor coefficients in φ² of [Mc0, Mc1, Mc2, Ms0/φ, Ms1/φ, Ms2/φ], float64 [terms, 6]."""
    rows = []
    for n in range(_SERIES_TERMS):
        sign = (-1.0) ** n
        cos_part = [sign / (math.factorial(2 * n) * (2 * n + m + 1)) for m in range(_MAX_MOMENT + 1)]
        sin_part = [sign / (math.factorial(2 * n + 1) * (2 * n + m + 2)) for m in range(_MAX_MOMENT + 1)]
        rows.append(cos_part + sin_part)
    return torch.tensor(rows, dtype=torch.float64)


_COEFFS = _series_coefficients()  # [terms, 6]


def _moments_series(phi: torch.Tensor) -> torch.Tensor:
    """Moments [..., 6] = (Mc0, Mc1, Mc2, Ms0, Ms1, Ms2) by Horner's rule in φ²."""
    coeffs = _COEFFS.to(phi.dtype)  # [terms, 6]
    z = (phi * phi).unsqueeze(-1)  # [..., 1]
    acc = coeffs[-1].expand(*phi.shape, 6)
    for c in coeffs.flip(0)[1:]:
        acc = acc * z + c
    scale = torch.cat([torch.ones_like(z).expand(*phi.shape, 3), phi.unsqueeze(-1).expand(*phi.shape, 3)], -1)
    return acc * scale


def _moments_closed(phi: torch.Tensor) -> torch.Tensor:
    """Moments [..., 6] in closed form; ``phi`` must be away from 0."""
    s, c = torch.sin(phi), torch.cos(phi)
    i1 = 1.0 / phi
    i2, i3 = i1 * i1, i1 * i1 * i1
    mc0 = s * i1
    ms0 = (1.0 - c) * i1
    mc1 = mc0 + (c - 1.0) * i2
    ms1 = (s - phi * c) * i2
    mc2 = mc0 + 2.0 * c * i2 - 2.0 * s * i3
    ms2 = -c * i1 + 2.0 * s * i2 + 2.0 * (c - 1.0) * i3
    return torch.stack([mc0, mc1, mc2, ms0, ms1, ms2], -1)


def moments(phi: torch.Tensor) -> torch.Tensor:
    """``[∫ s^m cos(φ s), m=0..2] + [∫ s^m sin(φ s), m=0..2]`` over s in [0, 1], shape [..., 6]."""
    small = phi.abs() < SERIES_PHI  # [...]
    series = _moments_series(torch.where(small, phi, torch.zeros_like(phi)))
    if bool(small.all()):
        return series
    closed = _moments_closed(torch.where(small, torch.ones_like(phi), phi))
    return torch.where(small.unsqueeze(-1), series, closed)


@dataclass
class _Steps:
    """Per-step quantities of a rollout, all [..., K] (``moments`` [..., K, 6])."""

    theta: torch.Tensor  # heading at the start of each step (not wrapped)
    speed: torch.Tensor  # speed at the start of each step
    speed_next: torch.Tensor  # speed at the end of each step
    acc: torch.Tensor
    yaw: torch.Tensor
    tau: torch.Tensor  # time spent moving within the step
    stops: torch.Tensor  # bool, the agent comes to rest within the step
    moments: torch.Tensor
    cos: torch.Tensor
    sin: torch.Tensor
    dx: torch.Tensor  # world-frame displacement of each step
    dy: torch.Tensor


def _steps(state0: torch.Tensor, controls: torch.Tensor, dt: float) -> _Steps:
    """Per-step quantities of the rollout from state0 [..., 4] under controls [..., K, 2]."""
    theta0, v0 = state0[..., THETA, None], state0[..., V, None].clamp_min(0.0)  # [..., 1]
    acc, yaw = controls[..., ACC], controls[..., YAW]  # [..., K]
    theta = theta0 + dt * (torch.cumsum(yaw, -1) - yaw)
    # Speeds clamped at 0 after every step: v_j = S_j - min(0, min_{m<=j} S_m), S_j the unclamped sum.
    unclamped = v0 + dt * torch.cumsum(acc, -1)
    speed_next = unclamped - torch.cummin(unclamped, -1).values.clamp_max(0.0)
    speed = torch.cat([v0, speed_next[..., :-1]], -1)
    stops = speed + acc * dt < 0.0
    safe_acc = torch.where(stops, acc, -torch.ones_like(acc))
    tau = torch.where(stops, speed / -safe_acc, torch.full_like(speed, dt))
    m = moments(yaw * tau)  # [..., K, 6]
    lx = speed * tau * m[..., 0] + acc * tau * tau * m[..., 1]
    ly = speed * tau * m[..., 3] + acc * tau * tau * m[..., 4]
    c, s = torch.cos(theta), torch.sin(theta)
    return _Steps(theta=theta, speed=speed, speed_next=speed_next, acc=acc, yaw=yaw, tau=tau, stops=stops,
                  moments=m, cos=c, sin=s, dx=c * lx - s * ly, dy=s * lx + c * ly)


def _states(state0: torch.Tensor, st: _Steps, dt: float) -> torch.Tensor:
    """States [..., K, 4] after each step."""
    x = state0[..., X, None] + torch.cumsum(st.dx, -1)
    y = state0[..., Y, None] + torch.cumsum(st.dy, -1)
    theta = wrap_angle(st.theta + st.yaw * dt)
    return torch.stack([x, y, theta, st.speed_next], -1)


def rollout(state0: torch.Tensor, controls: torch.Tensor, dt: float) -> torch.Tensor:
    """States after each control: [..., K, 4] from state0 [..., 4] and controls [..., K, 2]."""
    return _states(state0, _steps(state0, controls, dt), dt)


def step(state: torch.Tensor, control: torch.Tensor, dt: float) -> torch.Tensor:
    """State after one step of length ``dt``: [..., 4] from state [..., 4] and control [..., 2]."""
    return rollout(state, control.unsqueeze(-2), dt).squeeze(-2)


def rollout_jacobian(state0: torch.Tensor, controls: torch.Tensor, dt: float
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`rollout` and its Jacobian w.r.t. the controls: states [..., K, 4], jac [..., K, 4, K, 2].

    ``jac[..., j, c, i, u]`` is ∂state_j[c] / ∂controls_i[u]. The stopping time's own
    derivative drops out of the positions since the speed is 0 when the agent stops.
    """
    st = _steps(state0, controls, dt)
    states = _states(state0, st, dt)
    k = controls.shape[-2]
    mc0, mc1, mc2, ms0, ms1, ms2 = st.moments.unbind(-1)  # [..., K]
    tau2 = st.tau * st.tau
    v, a = st.speed, st.acc

    def world(lx: torch.Tensor, ly: torch.Tensor) -> torch.Tensor:
        return torch.stack([st.cos * lx - st.sin * ly, st.sin * lx + st.cos * ly], -1)  # [..., K, 2]

    d_speed = world(st.tau * mc0, st.tau * ms0)  # ∂Δp_j/∂v_j
    d_acc = world(tau2 * mc1, tau2 * ms1)  # ∂Δp_j/∂a_j
    d_yaw = world(-tau2 * (v * ms1 + a * st.tau * ms2), tau2 * (v * mc1 + a * st.tau * mc2))  # ∂Δp_j/∂ω_j
    d_theta = torch.stack([-st.dy, st.dx], -1)  # ∂Δp_j/∂θ_j
    idx = torch.arange(k, device=controls.device)
    eye = (idx[:, None] == idx[None, :]).to(controls.dtype)  # [K(j), K(i)]
    before = (idx[None, :] < idx[:, None]).to(controls.dtype)  # [K(j), K(i)], i < j
    # carries[..., j, i]: a_i still acts on the speed at the start of step j (i < j, no stop in i..j-1).
    stopped = st.stops.to(controls.dtype)
    stops_before = torch.cumsum(stopped, -1) - stopped  # [..., K], stops in steps < j
    carries = before * (stops_before.unsqueeze(-1) == stops_before.unsqueeze(-2)).to(controls.dtype)
    jd_acc = eye[..., None] * d_acc.unsqueeze(-2) + dt * carries[..., None] * d_speed.unsqueeze(-2)
    jd_yaw = eye[..., None] * d_yaw.unsqueeze(-2) + dt * before[..., None] * d_theta.unsqueeze(-2)
    jd = torch.cumsum(torch.stack([jd_acc, jd_yaw], -1), -4)  # [..., K(j), K(i), 2(xy), 2(u)]
    j_pos = jd.permute(*range(jd.ndim - 4), -4, -2, -3, -1)  # [..., K(j), 2, K(i), 2]
    after_or_at = eye + before  # [K(j), K(i)], i <= j
    carries_next = (eye + carries) * (1.0 - stopped).unsqueeze(-1)  # [..., K(j), K(i)]: a_i acts on speed after j
    zero = torch.zeros_like(carries_next)
    j_theta = torch.stack([zero, dt * after_or_at.expand_as(zero)], -1)  # [..., K(j), K(i), 2]
    j_speed = torch.stack([dt * carries_next, zero], -1)
    jac = torch.cat([j_pos, j_theta.unsqueeze(-3), j_speed.unsqueeze(-3)], -3)  # [..., K, 4, K, 2]
    return states, jac
