"""Closed-loop fine-tuning batches (``stage.closed_loop_every``): the model's own rollout, kept near the log by
choosing, at every step, the closest to the log's way of the model's top-k tokens (CAT-K, Zhang et al. 2025), with
the logged meta-actions injected; then trained teacher-forced on the rolled-out states, each frame's target the
*recovery* token: the logged control plus the correction that, held for ``lookahead`` frames on top of the log's
next controls, brings the agent back onto the log then (one Gauss-Newton step; on the log, the logged token).

On its own states a model's history no longer shows the logged maneuver unless it has begun it, so the injected
meta-action is what tells it a lane change or a turn is due: the training signal the teacher-forced stage lacks.
Spreading the correction over the lookahead keeps the targets about as smooth as the log's controls: a target that
undoes the whole deviation in one step is the vocabulary's extreme far more often than the log's tokens are.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from arma.kinematics import ActionVocab, rollout_jacobian, wrap_angle
from arma.models.batch import POSE_DIMS
from arma.models.foundation import FoundationModel
from arma.models.meta_action import MetaActionInjector
from arma.rollout.ctra_step import ctra_step_fn
from arma.rollout.engine import RolloutConfig, RolloutEngine
from arma.rollout.meta_source import MetaSource
from arma.training.collate import IGNORE, TrainBatch

MIN_HALF_LENGTH = 1.0  # m, the heading error's lever arm for agents of unknown or tiny size
RIDGE = 1e-3  # regularises the correction where the end pose barely depends on one of the controls (at rest)


def held_correction(state: Tensor, controls: Tensor, goal: Tensor, half_length: Tensor, dt: float) -> Tensor:
    """The control offset [..., 2] that, added to every one of ``controls`` [..., S, 2] from ``state`` [..., 4],
    brings the end pose closest to ``goal`` [..., 3] (position, and heading at ``half_length`` [...]): one
    Gauss-Newton step from no offset. 0 where the controls already reach the goal."""
    states, jac = rollout_jacobian(state, controls, dt)  # [..., S, 4], [..., S, 4, S, 2]
    error = states[..., -1, :POSE_DIMS] - goal  # [..., 3]
    error = torch.cat((error[..., :2], wrap_angle(error[..., 2:])), -1)
    held = jac[..., -1, :POSE_DIMS, :, :].sum(-2)  # [..., 3, 2]: d end pose / d offset held over every step
    scale = torch.stack((torch.ones_like(half_length), torch.ones_like(half_length), half_length), -1)  # [..., 3]
    j, e = scale[..., None] * held, scale * error
    normal = j.transpose(-1, -2) @ j + RIDGE * torch.eye(2, dtype=j.dtype, device=j.device)  # [..., 2, 2]
    return -torch.linalg.solve(normal, (j.transpose(-1, -2) @ e[..., None]))[..., 0]


class ClosestAmongTopK:
    """The rollout's token choice (``RolloutEngine(choose=...)``) and the recovery targets it records.

    At frame t the recovery control is the logged control a_t plus :func:`held_correction` over the log's next
    s = min(lookahead, last - t) controls, against the log at t + s; the engine's step takes the one of the
    model's ``top_k`` tokens nearest to it (controls scaled by the vocabulary's extent). The recovery target is its
    token (nearest grid point) where the whole lookahead fits in the window (a shorter one would ask a few steps to
    undo the deviation). Agents whose log is not valid at t + s take the model's top token and get no target.
    """

    def __init__(self, vocab: ActionVocab, dt: float, goal: Tensor, goal_valid: Tensor, log_tokens: Tensor,
                 half_length: Tensor, top_k: int, lookahead: int) -> None:
        """goal [B, N, T, ≥3] logged states, goal_valid [B, N, T], log_tokens [B, N, T] (-1 none: no control),
        half_length [B, N] (a batch of one rollout per scene)."""
        if top_k < 1 or lookahead < 1:
            raise ValueError(f"top_k={top_k} and lookahead={lookahead} must be >= 1")
        self.vocab = vocab = vocab.to(goal.device)
        logged = vocab.decode_controls(log_tokens.clamp_min(0)).to(goal.dtype)  # [B, N, T, 2]
        self.log_controls = torch.where(log_tokens[..., None] >= 0, logged, torch.zeros_like(logged))
        self.controls = vocab.decode_controls(torch.arange(vocab.size, device=goal.device)).to(goal.dtype)  # [d_a, 2]
        self.extent = self.controls.amax(0) - self.controls.amin(0)  # [2]
        self.dt, self.top_k, self.lookahead = dt, top_k, lookahead
        self.goal, self.goal_valid = goal[..., :POSE_DIMS], goal_valid
        self.half_length = half_length.clamp_min(MIN_HALF_LENGTH)
        self.targets = torch.full(goal_valid.shape, IGNORE, dtype=torch.long, device=goal.device)  # [B, N, T]

    def recovery(self, state: Tensor, frame: int) -> tuple[Tensor, Tensor]:
        """(recovery control [B, N, 2], whether the log is there to aim at [B, N]). state [B, N, 4]."""
        steps = min(self.lookahead, self.goal.shape[2] - 1 - frame)
        controls = self.log_controls[:, :, frame:frame + steps]  # [B, N, s, 2]
        offset = held_correction(state.to(self.goal.dtype), controls, self.goal[:, :, frame + steps],
                                 self.half_length, self.dt)
        return controls[:, :, 0] + offset, self.goal_valid[:, :, frame + steps]

    def __call__(self, logits: Tensor, state: Tensor, frame: int) -> Tensor:
        """Tokens of ``frame`` [B, N] from logits [B, N, d_a] at states [B, N, 4]; records the frame's targets."""
        control, known = self.recovery(state, frame)
        whole = frame + self.lookahead <= self.goal.shape[2] - 1
        candidates = logits.topk(min(self.top_k, logits.shape[-1]), dim=-1).indices  # [B, N, K]
        gap = ((self.controls[candidates] - control[:, :, None]) / self.extent).square().sum(-1)  # [B, N, K]
        closest = candidates.gather(-1, gap.argmin(-1, keepdim=True))[..., 0]
        self.targets[:, :, frame] = torch.where(known & whole, self.vocab.encode_controls(control), IGNORE)
        return torch.where(known, closest, candidates[..., 0])


def closed_loop_batch(foundation: FoundationModel, injector: MetaActionInjector, batch: TrainBatch, meta: Tensor,
                      top_k: int, lookahead: int, keep_env: bool = False) -> TrainBatch:
    """``batch`` with every simulated agent's frames after the current one replaced by its CAT-K rollout (``meta``
    [B, N, T] injected at every frame) and its tokens from the current frame on by the recovery targets; the
    history frames and tokens, and the agents the rollout does not simulate (their future invalid), as in a
    rollout. ``keep_env`` (a frozen environment encoder): with the rollout's T_env of the new states, else none."""
    inputs, current = batch.inputs, batch.current_index
    cfg = foundation.cfg
    vocab = ActionVocab(torch.tensor(cfg.acc_bins), torch.tensor(cfg.yaw_bins), persistent=False)
    choose = ClosestAmongTopK(vocab, cfg.dt, inputs.agent_state, inputs.agent_valid & inputs.agent_mask[..., None],
                              batch.tokens, inputs.agent_size[..., 0] / 2, top_k, lookahead)
    steps = inputs.num_frames - 1 - current
    engine = RolloutEngine(foundation, ctra_step_fn(vocab, cfg.dt),
                           RolloutConfig(num_rollouts=1, num_steps=steps, current_index=current, keep_env=keep_env),
                           injector=injector, choose=choose)
    given = torch.full_like(inputs.agent_type, int(MetaSource.GIVEN))
    result = engine.run(inputs, meta_actions=meta, meta_source=given)
    state, valid = result.states[:, 0].clone(), result.valid[:, 0].clone()  # [B, N, T, 4], [B, N, T]; cloned out
    # of inference mode, so that autograd may read them
    future = torch.arange(inputs.num_frames, device=state.device) >= current  # [T]
    tokens = torch.where(future, torch.where(valid, choose.targets, IGNORE), batch.tokens)
    rolled = dataclasses.replace(inputs, agent_state=state, agent_valid=valid)
    env = None if result.env is None else result.env[:, 0].clone()  # [B, N, T, D]
    return dataclasses.replace(batch, inputs=rolled, tokens=tokens, env=env)
