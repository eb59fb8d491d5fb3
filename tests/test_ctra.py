"""CTRA kinematics against closed-form motions, ω → 0 continuity, gradients and Jacobians."""

from __future__ import annotations

import math

import pytest
import torch

from arma.kinematics import rollout, rollout_jacobian, step, wrap_angle
from arma.kinematics.ctra import SERIES_PHI, _moments_closed, _moments_series, moments

DT = 0.1
F64 = torch.float64


def state(x: float, y: float, theta: float, v: float) -> torch.Tensor:
    return torch.tensor([x, y, theta, v], dtype=F64)


def control(a: float, w: float) -> torch.Tensor:
    return torch.tensor([a, w], dtype=F64)


def numeric_step(s: torch.Tensor, u: torch.Tensor, dt: float = DT, n: int = 4000) -> torch.Tensor:
    """Midpoint-rule integration of the clamped-speed CTRA ODE."""
    x, y, th, v = s.tolist()
    a, w = u.tolist()
    h = dt / n
    for i in range(n):
        t = (i + 0.5) * h
        speed = max(v + a * t, 0.0)
        x += speed * math.cos(th + w * t) * h
        y += speed * math.sin(th + w * t) * h
    return torch.tensor([x, y], dtype=F64)


def test_straight_line_at_constant_speed() -> None:
    out = rollout(state(1.0, 2.0, 0.3, 5.0), control(0.0, 0.0).expand(10, 2), DT)
    t = DT * torch.arange(1, 11, dtype=F64)
    torch.testing.assert_close(out[:, 0], 1.0 + 5.0 * t * math.cos(0.3))
    torch.testing.assert_close(out[:, 1], 2.0 + 5.0 * t * math.sin(0.3))
    torch.testing.assert_close(out[:, 2], torch.full((10,), 0.3, dtype=F64))
    torch.testing.assert_close(out[:, 3], torch.full((10,), 5.0, dtype=F64))


def test_constant_acceleration_straight() -> None:
    out = step(state(0.0, 0.0, 0.0, 3.0), control(2.0, 0.0), 1.0)
    torch.testing.assert_close(out, state(3.0 + 1.0, 0.0, 0.0, 5.0))


def test_constant_speed_circle_of_radius_v_over_omega() -> None:
    v, w, theta0 = 5.0, 0.5, 0.7
    steps = round(2 * math.pi / w / DT)  # 125.66 -> one full turn within a step
    out = rollout(state(0.0, 0.0, theta0, v), control(0.0, w).expand(steps, 2), DT)
    radius = v / w
    centre = torch.tensor([-radius * math.sin(theta0), radius * math.cos(theta0)], dtype=F64)
    dist = torch.linalg.norm(out[:, :2] - centre, dim=-1)
    torch.testing.assert_close(dist, torch.full_like(dist, radius))
    full_turn = rollout(state(0.0, 0.0, theta0, v), control(0.0, w / 2).expand(2, 2), 2 * math.pi / w)
    torch.testing.assert_close(full_turn[-1, :2], torch.zeros(2, dtype=F64), atol=1e-9, rtol=0)


def test_braking_to_a_stop_within_a_step() -> None:
    v0, a = 0.3, -6.0  # stops after 0.05 s, half of the step
    straight = step(state(0.0, 0.0, 0.0, v0), control(a, 0.0), DT)
    torch.testing.assert_close(straight, state(v0 * v0 / (2 * -a), 0.0, 0.0, 0.0))
    turning = step(state(0.0, 0.0, 0.0, v0), control(a, 0.2), DT)
    assert turning[3].item() == 0.0
    assert turning[2].item() == pytest.approx(0.2 * DT)  # the yaw rate keeps acting: turning on the spot
    torch.testing.assert_close(turning[:2], numeric_step(state(0.0, 0.0, 0.0, v0), control(a, 0.2)), atol=1e-7,
                               rtol=0)


def test_braking_rollout_stops_and_stays() -> None:
    v0, a = 5.0, -4.0
    out = rollout(state(0.0, 0.0, 0.0, v0), control(a, 0.0).expand(30, 2), DT)
    assert out[-1, 0].item() == pytest.approx(v0 * v0 / (2 * -a), abs=1e-12)
    assert torch.all(out[:, 3] >= 0.0) and out[-1, 3].item() == 0.0
    restart = rollout(out[-1], torch.tensor([[-3.0, 0.0], [2.0, 0.0]], dtype=F64), DT)
    assert restart[0, 3].item() == 0.0 and restart[1, 3].item() == pytest.approx(0.2)
    assert restart[1, 0].item() == pytest.approx(out[-1, 0].item() + 0.5 * 2.0 * DT * DT)


@pytest.mark.parametrize("s,u", [((1.0, 2.0, 0.3, 5.0), (2.0, 0.7)), ((0.0, 0.0, -2.0, 0.2), (-5.0, 1.0)),
                                 ((0.0, 0.0, 1.0, 3.0), (0.0, 20.0)), ((0.0, 0.0, 3.0, 12.0), (-1.0, -3.0))])
def test_matches_numeric_integration(s: tuple[float, ...], u: tuple[float, ...]) -> None:
    out = step(state(*s), control(*u), DT)
    torch.testing.assert_close(out[:2], numeric_step(state(*s), control(*u)), atol=1e-8, rtol=0)


def test_yaw_rate_to_zero_is_continuous() -> None:
    s = state(1.0, -1.0, 0.4, 7.0)
    at_zero = step(s, control(1.5, 0.0), DT)
    for w in (1e-12, 1e-8, 1e-5, -1e-5):
        torch.testing.assert_close(step(s, control(1.5, w), DT)[:2], at_zero[:2], atol=7.0 * DT * DT * abs(w) + 1e-12,
                                   rtol=0)
    edge = torch.tensor([SERIES_PHI, -SERIES_PHI], dtype=F64)
    torch.testing.assert_close(_moments_series(edge), _moments_closed(edge), atol=1e-13, rtol=0)
    assert moments(torch.zeros(1, dtype=F64)).tolist() == [[1.0, 0.5, 1.0 / 3.0, 0.0, 0.0, 0.0]]


def test_gradients_are_finite_at_zero_yaw_rate() -> None:
    s = state(1.0, -1.0, 0.4, 7.0).requires_grad_()
    u = control(1.5, 0.0).requires_grad_()
    step(s, u, DT).sum().backward()
    assert torch.isfinite(s.grad).all() and torch.isfinite(u.grad).all()
    assert torch.autograd.gradcheck(lambda uu: step(s.detach(), uu, DT), (u.detach().requires_grad_(),))
    zero_speed = control(0.0, 0.0).requires_grad_()
    step(state(0.0, 0.0, 0.0, 0.0), zero_speed, DT).sum().backward()
    assert torch.isfinite(zero_speed.grad).all()


def test_rollout_equals_repeated_steps_and_float32_works() -> None:
    gen = torch.Generator().manual_seed(0)
    controls = torch.randn(12, 2, generator=gen, dtype=F64) * torch.tensor([4.0, 1.0], dtype=F64)
    s = state(0.0, 0.0, 0.5, 1.0)
    seq = []
    for u in controls:
        s = step(s, u, DT)
        seq.append(s)
    torch.testing.assert_close(rollout(state(0.0, 0.0, 0.5, 1.0), controls, DT), torch.stack(seq))
    out32 = rollout(state(0.0, 0.0, 0.5, 1.0).float(), controls.float(), DT)
    assert out32.dtype == torch.float32
    torch.testing.assert_close(out32.double(), torch.stack(seq), atol=1e-5, rtol=0)


def test_batched_leading_dims() -> None:
    states = torch.rand(3, 5, 4, dtype=F64)
    controls = torch.rand(3, 5, 7, 2, dtype=F64) - 0.5
    out = rollout(states, controls, DT)
    assert out.shape == (3, 5, 7, 4)
    torch.testing.assert_close(out[2, 4], rollout(states[2, 4], controls[2, 4], DT))


@pytest.mark.parametrize("v0", [0.3, 1.0, 4.0])
def test_rollout_jacobian_matches_autograd(v0: float) -> None:
    gen = torch.Generator().manual_seed(int(v0 * 10))
    controls = torch.randn(6, 2, generator=gen, dtype=F64) * torch.tensor([6.0, 1.0], dtype=F64)
    s0 = state(0.5, -0.2, 0.5, v0)
    states, jac = rollout_jacobian(s0, controls, DT)
    torch.testing.assert_close(states, rollout(s0, controls, DT))
    expected = torch.autograd.functional.jacobian(lambda u: rollout(s0, u, DT), controls)  # [K, 4, K, 2]
    torch.testing.assert_close(jac, expected, atol=1e-12, rtol=0)


def test_wrap_angle() -> None:
    angles = torch.tensor([0.0, math.pi, -math.pi, 3 * math.pi / 2, -7.0], dtype=F64)
    wrapped = wrap_angle(angles)
    assert torch.all((wrapped >= -math.pi) & (wrapped < math.pi))
    torch.testing.assert_close(torch.cos(wrapped), torch.cos(angles))
    torch.testing.assert_close(torch.sin(wrapped), torch.sin(angles))

