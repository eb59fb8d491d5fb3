"""One-shot multi-modal regression baseline conditioned on a long-interval meta-action (paper §3, Eq. 3).

The foundation's scene encoder reads the history; a command embedding and K mode queries decode K future
trajectories of ``model.future_frames`` frames in each agent's own frame at the current step (SE(2)-invariant),
trained winner-take-all, with a mode classifier and a command classifier P(c | history).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as fn
from torch import Tensor, nn

from arma.models.batch import POSE_DIMS, STATE_HEADING, ModelBatch
from arma.models.config import ModelConfig, model_config
from arma.models.encoders import AgentEncoder, MapEncoder
from arma.models.foundation import FoundationModel, _zero_where_not
from arma.models.fusion import EnvironmentFusion
from arma.models.layers import mlp
from arma.models.meta_action import embedding_index
from arma.models.temporal import TemporalStack

SAMPLE_COMMAND = -2  # in a given command [B, N]: draw this agent's command from the command classifier
OFFSET_DIMS = 4  # per future frame: (dx, dy, sin dθ, cos dθ) in the agent frame at the current step


@dataclass
class RegressionOutput:
    """K trajectories per agent with their mode and command logits."""

    traj: Tensor  # [B, N, K, F, 3] (x, y, θ) in the scene frame, frames current + 1 .. current + F
    mode_logits: Tensor  # [B, N, K]
    command_logits: Tensor  # [B, N, d_c], from the history alone


class SceneEncoder(nn.Module):
    """The foundation's agent / map encoders, environment fusion and causal temporal stack, without its head.

    ``encode_map`` / ``encode_frames`` are the foundation's own methods run on these modules (same names), so
    the two encoders cannot drift apart and a foundation checkpoint's encoder weights load by name.
    """

    encode_map = FoundationModel.encode_map
    encode_frames = FoundationModel.encode_frames

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.agent_encoder = AgentEncoder(cfg)
        self.map_encoder = MapEncoder(cfg)
        self.fusion = EnvironmentFusion(cfg)
        self.history = TemporalStack(cfg, cfg.num_time_layers)

    def forward(self, batch: ModelBatch, current: int) -> Tensor:
        """Each agent's context at frame ``current`` from frames 0 .. current only -> [B, N, D]."""
        head = batch.head_frames(current + 1)
        env = self.encode_frames(head, 0, current + 1)  # [B, N, current + 1, D]
        return self.history(env, head.agent_keys())[:, :, current]


class RegressionModel(nn.Module):
    """History + command c -> K trajectories of F frames, mode logits and P(c | history) (Eq. 3)."""

    def __init__(self, cfg: ModelConfig | Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.cfg = model_config(cfg)
        d, hidden = self.cfg.d_model, self.cfg.ffn_mult * self.cfg.d_model
        self.encoder = SceneEncoder(self.cfg)
        self.command_embed = nn.Embedding(self.cfg.d_c + 1, d, padding_idx=self.cfg.d_c)  # last row: no command
        self.mode_queries = nn.Parameter(torch.randn(self.cfg.num_modes, d) / math.sqrt(d))  # [K, D]
        self.traj_head = mlp(d, hidden, self.cfg.future_frames * OFFSET_DIMS, norm_input=True)
        self.mode_head = mlp(d, hidden, self.cfg.num_modes, norm_input=True)
        self.command_head = mlp(d, hidden, self.cfg.d_c, norm_input=True)

    def forward(self, batch: ModelBatch, command: Tensor, current: int) -> RegressionOutput:
        """command [B, N] long (-1 = none). Teacher-forced in training: pass the long-interval label."""
        context = self.encoder(batch, current)  # [B, N, D]
        traj, mode_logits = self._decode(context, command, current_pose(batch, current))
        return RegressionOutput(traj=traj, mode_logits=mode_logits, command_logits=self.command_head(context))

    def _decode(self, context: Tensor, command: Tensor, pose: Tensor) -> tuple[Tensor, Tensor]:
        """context [..., N, D], command [..., N], pose [..., N, 3] -> traj [..., N, K, F, 3], logits [..., N, K]."""
        h = context + self.command_embed(embedding_index(command, self.cfg.d_c))  # [..., N, D]
        offsets = self.traj_head(h[..., None, :] + self.mode_queries)  # [..., N, K, F * 4]
        offsets = offsets.unflatten(-1, (self.cfg.future_frames, OFFSET_DIMS))  # [..., N, K, F, 4]
        return to_scene_frame(offsets, pose[..., None, None, :]), self.mode_head(h)

    def loss(self, out: RegressionOutput, log_state: Tensor, log_valid: Tensor, long_label: Tensor,
             agent_mask: Tensor, current: int) -> dict[str, Tensor]:
        """Winner-take-all trajectory loss + mode CE + command CE, each a mean over its agents.

        log_state [B, N, T, 5] (x, y, θ, vx, vy; may hold NaN where invalid), log_valid [B, N, T],
        long_label [B, N] (-1 = ignore), agent_mask [B, N]. Frames past T count as invalid. Keys: ``loss``
        (traj + mode + command), ``traj``, ``mode``, ``command`` and ``count`` (agents with a valid future).
        """
        target, future_valid = future_targets(log_state, log_valid, current, self.cfg.future_frames)
        now_valid = agent_mask & log_valid[:, :, current]  # [B, N]
        used = now_valid & future_valid.any(dim=-1)  # [B, N]
        origin = _zero_where_not(log_state[:, :, current, :POSE_DIMS], now_valid[..., None])  # [B, N, 3]
        best = best_modes(out.traj, target, future_valid)  # [B, N]
        chosen = out.traj.gather(2, best[:, :, None, None, None].expand(-1, -1, 1, *out.traj.shape[3:]))[:, :, 0]
        traj = masked_mean(traj_error(chosen, target, future_valid, origin[:, :, STATE_HEADING]), used, out.traj)
        mode = masked_mean(fn.cross_entropy(out.mode_logits.flatten(0, 1), best.flatten(), reduction="none")
                           .view_as(used), used, out.mode_logits)
        labelled = now_valid & (long_label >= 0)  # [B, N]
        command = masked_mean(fn.cross_entropy(out.command_logits.flatten(0, 1), long_label.clamp(min=0).flatten(),
                                               reduction="none").view_as(labelled), labelled, out.command_logits)
        return {"loss": traj + mode + command, "traj": traj, "mode": mode, "command": command,
                "count": used.sum().to(traj.dtype)}

    @torch.no_grad()
    def sample(self, batch: ModelBatch, command: Tensor | None, num_samples: int, current: int,
               generator: torch.Generator | None = None, temperature: float = 1.0) -> tuple[Tensor, Tensor]:
        """R = ``num_samples`` futures per agent -> states [B, R, N, F, 4] (x, y, θ, v), commands [B, R, N].

        A given ``command`` [B, N] (-1 = none) is used for every sample; its SAMPLE_COMMAND entries, or every entry
        when ``command`` is None, are drawn per (sample, agent) from the command logits. A mode is then drawn per
        (sample, agent); ``temperature`` divides both logits (0 = argmax). Speed is the finite-difference speed of
        the positions, the first from the current one.
        """
        context = self.encoder(batch, current)  # [B, N, D]
        pose = current_pose(batch, current)  # [B, N, 3]
        sampled = draw(self.command_head(context), num_samples, temperature, generator)  # [B, R, N]
        sampled = sampled.masked_fill(~batch.agent_mask[:, None], -1)
        if command is None:
            command = sampled
        else:
            given = command[:, None].expand(-1, num_samples, -1)
            command = torch.where(given == SAMPLE_COMMAND, sampled, given)
        r = num_samples
        traj, mode_logits = self._decode(context[:, None].expand(-1, r, -1, -1), command,
                                         pose[:, None].expand(-1, r, -1, -1))  # [B, R, N, K, F, 3], [B, R, N, K]
        mode = draw(mode_logits, 1, temperature, generator)[:, 0]  # [B, R, N]
        chosen = traj.gather(3, mode[..., None, None, None].expand(*mode.shape, 1, *traj.shape[4:]))[:, :, :, 0]
        return with_speed(chosen, pose[:, None].expand(-1, r, -1, -1), self.cfg.dt), command


def current_pose(batch: ModelBatch, current: int) -> Tensor:
    """[B, N, 3] (x, y, θ) at frame ``current``, 0 for padding or invalid agents (which may hold NaN)."""
    keep = batch.agent_keys()[:, :, current, None]
    return _zero_where_not(batch.agent_state[:, :, current, :POSE_DIMS], keep)


def to_scene_frame(offsets: Tensor, pose: Tensor) -> Tensor:
    """offsets [..., F, 4] (dx, dy, sin dθ, cos dθ) in the frame of ``pose`` [..., 1, 3] -> [..., F, 3] scene."""
    cos, sin = pose[..., 2].cos(), pose[..., 2].sin()
    dx, dy = offsets[..., 0], offsets[..., 1]
    x = pose[..., 0] + cos * dx - sin * dy
    y = pose[..., 1] + sin * dx + cos * dy
    heading = pose[..., 2] + torch.atan2(offsets[..., 2], offsets[..., 3])
    return torch.stack((x, y, heading), dim=-1)


def future_targets(log_state: Tensor, log_valid: Tensor, current: int, frames: int) -> tuple[Tensor, Tensor]:
    """Logged poses of frames current + 1 .. current + F -> [B, N, F, 3] (0 where invalid), valid [B, N, F]."""
    pose = log_state[:, :, current + 1:current + 1 + frames, :POSE_DIMS]
    valid = log_valid[:, :, current + 1:current + 1 + frames]
    missing = frames - valid.shape[2]  # the window ends before the horizon
    pose, valid = fn.pad(pose, (0, 0, 0, missing)), fn.pad(valid, (0, missing), value=False)
    return _zero_where_not(pose, valid[..., None]), valid


def best_modes(traj: Tensor, target: Tensor, valid: Tensor) -> Tensor:
    """k* of each agent: least mean L2 displacement over valid frames. traj [B, N, K, F, 3] -> [B, N] long."""
    dist = (traj[..., :2].detach() - target[:, :, None, :, :2]).norm(dim=-1)  # [B, N, K, F]
    return (dist * valid[:, :, None]).sum(dim=-1).argmin(dim=-1)


def traj_error(pred: Tensor, target: Tensor, valid: Tensor, heading: Tensor) -> Tensor:
    """Smooth-L1 position + (1 - cos Δθ) heading error, mean over valid frames -> [B, N].

    pred / target [B, N, F, 3]; the position error is taken in the agent frame at the current step (``heading``
    [B, N]) so the loss does not depend on the scene frame.
    """
    dx, dy = (pred[..., :2] - target[..., :2]).unbind(dim=-1)  # [B, N, F]
    cos, sin = heading.cos()[..., None], heading.sin()[..., None]
    local = torch.stack((cos * dx + sin * dy, cos * dy - sin * dx), dim=-1)  # rotated by -heading
    position = fn.smooth_l1_loss(local, torch.zeros_like(local), reduction="none").sum(dim=-1)  # [B, N, F]
    error = position + 1.0 - (pred[..., 2] - target[..., 2]).cos()
    return (error * valid).sum(dim=-1) / valid.sum(dim=-1).clamp(min=1)


def masked_mean(values: Tensor, keep: Tensor, anchor: Tensor) -> Tensor:
    """Mean of ``values`` where ``keep``; an empty selection gives a zero tied to ``anchor``'s graph."""
    if not keep.any():
        return anchor.sum() * 0.0
    return values[keep].mean()


def draw(logits: Tensor, num_samples: int, temperature: float, generator: torch.Generator | None) -> Tensor:
    """Classes drawn from softmax(logits / temperature) (0 = argmax). logits [B, N, C] -> [B, R, N] long."""
    if temperature == 0:
        return logits.argmax(dim=-1)[:, None].expand(-1, num_samples, *logits.shape[1:-1]).clone()
    probs = (logits / temperature).softmax(dim=-1).flatten(0, -2)  # [B * N, C]
    picks = torch.multinomial(probs, num_samples, replacement=True, generator=generator)  # [B * N, R]
    return picks.view(*logits.shape[:-1], num_samples).movedim(-1, 1)


def with_speed(traj: Tensor, pose: Tensor, dt: float) -> Tensor:
    """traj [..., F, 3] after ``pose`` [..., 3] -> [..., F, 4] with speed from finite differences over ``dt``."""
    xy = torch.cat((pose[..., None, :2], traj[..., :2]), dim=-2)  # [..., F + 1, 2]
    speed = (xy[..., 1:, :] - xy[..., :-1, :]).norm(dim=-1) / dt  # [..., F]
    return torch.cat((traj, speed[..., None]), dim=-1)
