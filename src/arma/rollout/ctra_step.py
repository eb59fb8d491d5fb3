"""The rollout's step function: decode control tokens with the vocabulary, integrate with CTRA."""

from __future__ import annotations

from collections.abc import Callable

from torch import Tensor

from arma.kinematics import ActionVocab, step


def ctra_step_fn(vocab: ActionVocab, dt: float) -> Callable[[Tensor, Tensor], Tensor]:
    """``step_fn(state [..., 4] (x, y, θ, v), token [...]) -> next state [..., 4]`` (exact CTRA over ``dt``)."""

    def step_fn(state: Tensor, token: Tensor) -> Tensor:
        control = vocab.to(state.device).decode_controls(token.clamp_min(0)).to(state)  # [..., 2] (acc, yaw)
        return step(state, control, dt)

    return step_fn
