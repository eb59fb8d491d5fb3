"""End poses of every token of the vocabulary taken first and followed by one given control sequence, per agent:
what closed-loop fine-tuning scores each step's candidates by.

Exactly :func:`arma.kinematics.ctra.rollout`'s, at a fraction of its cost: while nothing stops, each step's
moments depend on its yaw rate alone (shared by every agent for the first step's grid, by every candidate for the
follow-up), and the follow-up's displacement is linear in the speed it starts at. Candidates at rest that brake do not
move; the others that stop on the way are integrated by :func:`rollout` itself.
"""

from __future__ import annotations

import torch
from torch import Tensor

from arma.kinematics.ctra import THETA, V, X, Y, moments, rollout
from arma.kinematics.vocab import ActionVocab


def first_steps(state: Tensor, vocab: ActionVocab, dt: float) -> Tensor:
    """States after one step of every token: state [M, 4] -> [M, d_a, 4] (token = acc index * n_yaw + yaw index)."""
    acc, yaw = vocab.acc_bins.to(state)[:, None], vocab.yaw_bins.to(state)  # [A, 1], [Y]
    m = moments(yaw * dt)  # [Y, 6]
    speed = state[:, V, None, None].clamp_min(0.0)  # [M, 1, 1]
    lx = speed * dt * m[:, 0] + acc * dt * dt * m[:, 1]  # [M, A, Y]
    ly = speed * dt * m[:, 3] + acc * dt * dt * m[:, 4]
    cos, sin = state[:, THETA, None, None].cos(), state[:, THETA, None, None].sin()
    x = state[:, X, None, None] + cos * lx - sin * ly
    y = state[:, Y, None, None] + sin * lx + cos * ly
    theta = (state[:, THETA, None, None] + yaw * dt).expand_as(x)
    after = (speed + acc * dt).expand_as(x)
    still = (after < 0) & (speed == 0)  # braking at rest: no motion
    x, y = torch.where(still, state[:, X, None, None], x), torch.where(still, state[:, Y, None, None], y)
    out = torch.stack((x, y, theta, after.clamp_min(0.0)), -1).flatten(1, 2)  # [M, d_a, 4]
    stops = ((after < 0) & ~still).flatten(1)  # [M, d_a]: braking to rest within the step
    if stops.any():
        rows, tokens = stops.nonzero(as_tuple=True)
        controls = vocab.decode_controls(tokens).to(state)[:, None]  # [K, 1, 2]
        out[rows, tokens] = rollout(state[rows], controls, dt)[:, 0]
    return out


def followed_poses(start: Tensor, then: Tensor, dt: float) -> Tensor:
    """Poses after ``then`` [M, S, 2] from each of C start states [M, C, 4] -> [M, C, 3] (heading not wrapped)."""
    if then.shape[1] == 0:
        return start[..., :THETA + 1]
    acc, yaw = then[..., 0], then[..., 1]  # [M, S]
    offset = dt * (acc.cumsum(-1) - acc)  # speed gained before each step
    phi = dt * (yaw.cumsum(-1) - yaw)  # heading turned before each step
    m = moments(yaw * dt)  # [M, S, 6]
    cos, sin = phi.cos(), phi.sin()

    def turned(lx: Tensor, ly: Tensor) -> Tensor:  # Σ over steps of R(φ) (lx, ly) -> [M, 2]
        return torch.stack(((cos * lx - sin * ly).sum(-1), (sin * lx + cos * ly).sum(-1)), -1)

    per_speed = turned(dt * m[..., 0], dt * m[..., 3])  # [M, 2]
    fixed = turned(offset * dt * m[..., 0] + acc * dt * dt * m[..., 1],
                   offset * dt * m[..., 3] + acc * dt * dt * m[..., 4])
    speed, theta = start[..., V], start[..., THETA]  # [M, C]
    local = speed[..., None] * per_speed[:, None] + fixed[:, None]  # [M, C, 2]
    x = start[..., X] + theta.cos() * local[..., 0] - theta.sin() * local[..., 1]
    y = start[..., Y] + theta.sin() * local[..., 0] + theta.cos() * local[..., 1]
    out = torch.stack((x, y, theta + dt * yaw.sum(-1, keepdim=True)), -1)
    still = (speed == 0) & (acc <= 0).all(-1, keepdim=True)  # [M, C]: at rest and never speeding up
    out[..., :THETA] = torch.where(still[..., None], start[..., :THETA], out[..., :THETA])
    stops = (speed < -(dt * acc.cumsum(-1)).amin(-1, keepdim=True)) & ~still  # [M, C]: comes to rest on the way
    if stops.any():
        rows, cols = stops.nonzero(as_tuple=True)
        out[rows, cols] = rollout(start[rows, cols], then[rows], dt)[:, -1, :THETA + 1]
    return out


def token_end_poses(state: Tensor, vocab: ActionVocab, then: Tensor, dt: float) -> Tensor:
    """Poses after every token then ``then`` [M, S, 2], from states [M, 4] -> [M, d_a, 3] (heading not wrapped)."""
    return followed_poses(first_steps(state, vocab, dt), then, dt)
