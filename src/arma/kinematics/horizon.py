"""Batched Gauss-Newton fit of k CTRA controls to k target states (the inner MPC problem).

Minimises over u = (a_0, ω_0, ..., a_{k-1}, ω_{k-1}), for every row at once,

    Σ_j ‖W_j (x_{j+1}(u) − x̂_{j+1})‖²  +  ‖Λ u‖²  +  ‖S Δu‖²

where x_{j+1} is the CTRA rollout from the current state, W_j the per-channel
weights times the target mask, Λ a small pull towards zero controls and S a
penalty on control changes within the horizon. Jacobians come analytically
from :func:`arma.kinematics.ctra.rollout_jacobian`.
"""

from __future__ import annotations

import torch

from arma.kinematics.config import InferenceConfig
from arma.kinematics.ctra import CONTROL_DIM, STATE_DIM, THETA, rollout_jacobian, wrap_angle


def residual_weights(cfg: InferenceConfig, dtype: torch.dtype) -> torch.Tensor:
    """Per-channel weights of (x, y, θ, v), [4]."""
    return torch.tensor([cfg.position_weight, cfg.position_weight, cfg.heading_weight, cfg.speed_weight],
                        dtype=dtype)


def prior_matrix(cfg: InferenceConfig, horizon: int, dtype: torch.dtype) -> torch.Tensor:
    """Regulariser + smoothness as one PSD matrix over the interleaved controls (a_0, ω_0, a_1, ...), [2k, 2k]."""
    reg = torch.tensor([cfg.acc_reg, cfg.yaw_reg], dtype=dtype) ** 2  # [2]
    smooth = torch.tensor([cfg.acc_smooth, cfg.yaw_smooth], dtype=dtype) ** 2  # [2]
    diff = torch.eye(horizon, dtype=dtype)[1:] - torch.eye(horizon, dtype=dtype)[:-1]  # [k-1, k]
    smooth_k = diff.T @ diff  # [k, k]
    return torch.kron(torch.eye(horizon, dtype=dtype), torch.diag(reg)) + torch.kron(smooth_k, torch.diag(smooth))


def fit_controls(state0: torch.Tensor, controls: torch.Tensor, target: torch.Tensor, weight: torch.Tensor,
                 prior: torch.Tensor, damping: float, iterations: int, dt: float,
                 lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Controls [R, k, 2] after ``iterations`` Gauss-Newton steps from ``controls``.

    state0 [R, 4]; target [R, k, 4]; weight [R, k, 4] (0 masks a residual); prior [2k, 2k];
    ``damping`` is the Levenberg-Marquardt diagonal added to the normal matrix only. Every iterate is
    projected onto the box ``lower`` <= control <= ``upper`` ([2] each: the vocabulary's extent), so the
    fit plans with controls the tokens can express.
    """
    r, k, _ = controls.shape
    u = controls.reshape(r, CONTROL_DIM * k)  # [R, 2k]
    for _ in range(iterations):
        states, tangents = rollout_jacobian(state0, u.view(r, k, CONTROL_DIM), dt)  # [R, k, 4], [R, k, 4, k, 2]
        err = states - target  # [R, k, 4]
        err[..., THETA] = wrap_angle(err[..., THETA])
        res = (weight * err).reshape(r, STATE_DIM * k, 1)  # [R, 4k, 1]
        jac = (weight[..., None, None] * tangents).reshape(r, STATE_DIM * k, CONTROL_DIM * k)  # [R, 4k, 2k]
        jac_t = jac.transpose(1, 2)  # [R, 2k, 4k]
        hess = jac_t @ jac + prior  # [R, 2k, 2k]
        hess.diagonal(dim1=1, dim2=2).add_(damping)
        grad = jac_t @ res + (u @ prior).unsqueeze(-1)  # [R, 2k, 1]
        chol, _ = torch.linalg.cholesky_ex(hess)
        u = u - torch.cholesky_solve(grad, chol).squeeze(-1)
        u = torch.maximum(torch.minimum(u.view(r, k, CONTROL_DIM), upper), lower).view(r, CONTROL_DIM * k)
    return u.view(r, k, CONTROL_DIM)
