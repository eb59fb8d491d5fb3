"""Closed-loop fine-tuning batches (``stage.closed_loop_every``): the model's own rollout, kept near the log by
choosing, at every step, the closest to the log among its top-k tokens (CAT-K, Zhang et al. 2025), with the logged
meta-actions injected; then trained teacher-forced on the rolled-out states, each frame's target the *recovery*
token: the one that, followed by the log's next ``lookahead`` - 1 tokens, brings the agent closest to where the log is
then (on the log, the logged token).

On its own states a model's history no longer shows the logged maneuver unless it has begun it, so the injected
meta-action is what tells it a lane change or a turn is due: the training signal the teacher-forced stage lacks.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from arma.kinematics import ActionVocab, wrap_angle
from arma.kinematics.candidates import token_end_poses
from arma.models.batch import POSE_DIMS
from arma.models.foundation import FoundationModel
from arma.models.meta_action import MetaActionInjector
from arma.rollout.ctra_step import ctra_step_fn
from arma.rollout.engine import RolloutConfig, RolloutEngine
from arma.rollout.meta_source import MetaSource
from arma.training.collate import IGNORE, TrainBatch

MIN_HALF_LENGTH = 1.0  # m, the heading error's lever arm for agents of unknown or tiny size
TIE = 1e-6  # m², errors this close to the best count as the best


def pose_error(pose: Tensor, goal: Tensor, half_length: Tensor) -> Tensor:
    """Squared distance of two poses: position plus the heading error at ``half_length`` (about the mean squared
    distance of the box's front and back centres). pose, goal [..., 3] (x, y, θ); half_length broadcastable to
    [...] -> [...]."""
    position = (pose[..., :2] - goal[..., :2]).square().sum(-1)
    return position + (half_length * wrap_angle(pose[..., 2] - goal[..., 2])).square()


class ClosestAmongTopK:
    """The rollout's token choice (``RolloutEngine(choose=...)``) and the recovery targets it records.

    At frame t, each token followed by the log's own next s - 1 tokens (s = min(lookahead, last - t)) is scored by
    :func:`pose_error` against the log at t + s: on the log the logged token scores 0. The engine's step takes the
    best of the model's ``top_k`` tokens, the recovery target is the best of all tokens. Agents whose log is not
    valid at t + s take the model's top token and get no target. Ties go to the logged token (targets) and to the
    model's likelier token (choice).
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
        self.log_tokens = log_tokens
        self.dt, self.top_k, self.lookahead = dt, top_k, lookahead
        self.goal, self.goal_valid = goal[..., :POSE_DIMS], goal_valid
        self.half_length = half_length.clamp_min(MIN_HALF_LENGTH)
        self.targets = torch.full(goal_valid.shape, IGNORE, dtype=torch.long, device=goal.device)  # [B, N, T]

    def errors(self, state: Tensor, frame: int) -> tuple[Tensor, Tensor]:
        """(error of every token [B, N, d_a], 0 where the log is not there to compare; whether it is [B, N]).
        state [B, N, 4]."""
        steps = min(self.lookahead, self.goal.shape[2] - 1 - frame)
        known = self.goal_valid[:, :, frame + steps]  # [B, N]
        then = self.log_controls[:, :, frame + 1:frame + steps][known]  # [M, s - 1, 2]
        end = token_end_poses(state[known], self.vocab, then, self.dt)  # [M, d_a, 3]
        error = state.new_zeros(*known.shape, self.vocab.size)
        error[known] = pose_error(end, self.goal[:, :, frame + steps][known][:, None], self.half_length[known][:, None])
        return error, known

    def recovery(self, error: Tensor, frame: int) -> Tensor:
        """[B, N] the best token of ``error`` [B, N, d_a]; the logged one where it ties the best (within
        ``TIE`` m²: a stopped agent, say, reaches the same pose under every braking token)."""
        logged = self.log_tokens[:, :, frame]  # [B, N]
        best = error.min(-1)
        tied = error.gather(-1, logged.clamp_min(0)[..., None])[..., 0] <= best.values + TIE
        return torch.where((logged >= 0) & tied, logged, best.indices)

    def __call__(self, logits: Tensor, state: Tensor, frame: int) -> Tensor:
        """Tokens of ``frame`` [B, N] from logits [B, N, d_a] at states [B, N, 4]; records the frame's targets."""
        error, known = self.errors(state.to(self.goal.dtype), frame)
        candidates = logits.topk(min(self.top_k, logits.shape[-1]), dim=-1).indices  # [B, N, K]
        closest = candidates.gather(-1, error.gather(-1, candidates).argmin(-1, keepdim=True))[..., 0]
        self.targets[:, :, frame] = torch.where(known, self.recovery(error, frame), IGNORE)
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
