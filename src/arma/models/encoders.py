"""Agent and map tokenisers (paper App. B.1, B.2): pose-free features, poses enter only through RoPE."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from arma.kinematics.vocab import ActionVocab
from arma.models.batch import STATE_HEADING, STATE_SPEED
from arma.models.config import ModelConfig
from arma.models.layers import mlp

AGENT_FEATURES = ("speed", "length", "width", "height", "acceleration", "yaw_rate", "has_previous")
# Typical magnitude of each feature (m/s, m, m, m, m/s², rad/s, 1): the Fourier features see feature / scale.
FEATURE_SCALES = (10.0, 5.0, 5.0, 5.0, 6.0, 1.6, 1.0)
_ACCELERATION = AGENT_FEATURES.index("acceleration")  # the features the previous-token embedding reads
_YAW_RATE = AGENT_FEATURES.index("yaw_rate")
_HAS_PREVIOUS = AGENT_FEATURES.index("has_previous")
# model.leader_features: the nearest agent ahead whose footprint overlaps the agent's laterally, in its frame
LEADER_FEATURES = ("leader_gap", "leader_closing_speed", "leader_acceleration", "has_leader")
LEADER_SCALES = (50.0, 10.0, 6.0, 1.0)  # m, m/s, m/s², 1
LEADER_RANGE = 50.0  # m: leaders further ahead (bumper to bumper) count as none; the gap of none reads as this
VECTOR_FEATURES = 4  # a polyline segment: start (x, y), end (x, y) in the polyline's local frame


def agent_features(state: Tensor, size: Tensor, valid: Tensor, dt: float) -> Tensor:
    """Per-frame scalars invariant to the scene frame. state [B, N, F, 4], size [B, N, 3], valid [B, N, F].

    Returns [B, N, F, 7] (AGENT_FEATURES); the finite differences use the previous frame of the window.
    """
    prev = torch.cat((state[:, :, :1], state[:, :, :-1]), dim=2)  # [B, N, F, 4]
    has_prev = torch.cat((torch.zeros_like(valid[:, :, :1]), valid[:, :, :-1]), dim=2) & valid  # [B, N, F]
    gate = has_prev.to(state.dtype)
    speed = state[..., STATE_SPEED]
    dheading = state[..., STATE_HEADING] - prev[..., STATE_HEADING]
    yaw_rate = torch.atan2(dheading.sin(), dheading.cos()) / dt * gate
    acceleration = (speed - prev[..., STATE_SPEED]) / dt * gate
    dims = size[:, :, None, :].expand(*speed.shape, size.shape[-1])  # [B, N, F, 3]
    return torch.cat((speed[..., None], dims, acceleration[..., None], yaw_rate[..., None], gate[..., None]),
                     dim=-1)


def leader_features(state: Tensor, size: Tensor, valid: Tensor, acceleration: Tensor) -> Tensor:
    """Per-frame features of each agent's leader, in the agent's own frame (SE(2)-invariant, frame t reads frame t).

    The leader is the nearest other valid agent ahead (longitudinal offset > 0, heading within 90°) whose footprint
    overlaps the agent's laterally (|lateral offset| < half the sum of the widths) with a bumper-to-bumper gap
    under LEADER_RANGE. state [B, N, F, 4], size [B, N, 3], valid [B, N, F], acceleration [B, N, F] -> [B, N, F, 4]
    (LEADER_FEATURES: gap (m; LEADER_RANGE if none), closing speed v - v_leader cos Δθ (m/s), the leader's
    acceleration (m/s²), has_leader); 0 for the last three where there is no leader.
    """
    xy, heading, speed = state[..., :STATE_HEADING], state[..., STATE_HEADING], state[..., STATE_SPEED]
    cos, sin = heading.cos(), heading.sin()  # [B, N, F]
    offset = (xy[:, None] - xy[:, :, None]).movedim(-2, 1)  # [B, F, N (agent), N (other), 2]: other - agent
    c, s = cos.transpose(1, 2)[..., None], sin.transpose(1, 2)[..., None]  # [B, F, N, 1]
    ahead = offset[..., 0] * c + offset[..., 1] * s  # [B, F, N, N] along the agent's heading
    lateral = offset[..., 1] * c - offset[..., 0] * s
    length, width = size[..., 0], size[..., 1]  # [B, N]
    gap = ahead - 0.5 * (length[:, None, :, None] + length[:, None, None, :])  # bumper to bumper
    relative = heading.transpose(1, 2)[..., None, :] - heading.transpose(1, 2)[..., :, None]  # [B, F, N, N]
    seen = valid.transpose(1, 2)  # [B, F, N]
    # ahead > 0 also leaves the agent itself out
    candidate = (seen[..., :, None] & seen[..., None, :] & (ahead > 0) & (relative.cos() > 0)
                 & (lateral.abs() < 0.5 * (width[:, None, :, None] + width[:, None, None, :]))
                 & (gap < LEADER_RANGE))
    nearest = torch.where(candidate, ahead, torch.full_like(ahead, torch.inf)).argmin(-1, keepdim=True)
    found = candidate.gather(-1, nearest).squeeze(-1)  # [B, F, N]
    pick = lambda x: x.gather(-1, nearest).squeeze(-1)  # noqa: E731 - [B, F, N, N] -> the leader's [B, F, N]
    other_speed = speed.transpose(1, 2)[..., None, :].expand_as(ahead)
    other_acceleration = acceleration.transpose(1, 2)[..., None, :].expand_as(ahead)
    closing = speed.transpose(1, 2) - pick(other_speed) * pick(relative).cos()
    zero = torch.zeros((), dtype=state.dtype, device=state.device)
    out = torch.stack((torch.where(found, pick(gap).clamp(min=0.0), zero + LEADER_RANGE),
                       torch.where(found, closing, zero), torch.where(found, pick(other_acceleration), zero),
                       found.to(state.dtype)), dim=-1)  # [B, F, N, 4]
    return out.transpose(1, 2)


def fourier_features(features: Tensor, frequencies: int, scales: tuple[float, ...] = FEATURE_SCALES) -> Tensor:
    """features [..., C] -> [..., C + 2·C·frequencies]: each feature, then sin / cos of π·2^j·feature / scale."""
    if frequencies == 0:
        return features
    scaled = features / features.new_tensor(scales)  # [..., C]
    octaves = torch.pi * 2.0 ** torch.arange(frequencies, dtype=features.dtype, device=features.device)  # [J]
    angle = (scaled[..., None] * octaves).flatten(-2)  # [..., C·J]
    return torch.cat((features, angle.sin(), angle.cos()), dim=-1)


class PreviousToken(nn.Module):
    """Embedding of the control token that led from the previous frame to the current one (``model.prev_token``),
    plus, with ``model.prev_token_lags`` = L > 1, one embedding each of the L - 1 tokens before it.

    The token is read off the agent features (the vocabulary's nearest grid point of the acceleration and yaw
    rate), so it needs no input beyond the states and is exactly the token the states were rolled out with,
    wherever the speed was not clamped at 0 within the step; frames without a previous frame get their own row,
    as do earlier tokens from before the frames given.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.vocab = ActionVocab(torch.tensor(cfg.acc_bins), torch.tensor(cfg.yaw_bins), persistent=False)
        self.none = cfg.d_a
        self.embed = nn.Embedding(cfg.d_a + 1, cfg.d_model)
        self.earlier = nn.ModuleList(nn.Embedding(cfg.d_a + 1, cfg.d_model) for _ in range(cfg.prev_token_lags - 1))

    def tokens(self, features: Tensor) -> Tensor:
        """features [..., 7] (AGENT_FEATURES) -> [...] long, d_a where there is no previous frame."""
        token = self.vocab.encode(features[..., _ACCELERATION], features[..., _YAW_RATE])
        return torch.where(features[..., _HAS_PREVIOUS] > 0.5, token, self.none)

    def forward(self, features: Tensor) -> Tensor:
        """features [B, N, F, 7] -> [B, N, F, D]."""
        token = self.tokens(features)  # [B, N, F]
        frames, earlier = token.shape[-1], len(self.earlier)
        padded = torch.cat((token.new_full((*token.shape[:-1], earlier), self.none), token), dim=-1)  # [B, N, L-1+F]
        out = self.embed(token)
        for lag, table in enumerate(self.earlier, start=1):  # the token lag frames before the previous one
            out = out + table(padded[..., earlier - lag:earlier - lag + frames])
        return out


class AgentEncoder(nn.Module):
    """MLP over per-frame scalars (optionally with their Fourier features; with ``model.leader_features`` the
    leader's too) plus an agent-type embedding and, with ``model.prev_token``, an embedding of the previous
    control token."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.frequencies = cfg.agent_feature_frequencies
        self.leader = cfg.leader_features
        self.scales = FEATURE_SCALES + (LEADER_SCALES if self.leader else ())
        width = len(self.scales) * (1 + 2 * self.frequencies)
        self.mlp = mlp(width, cfg.d_model, cfg.d_model)
        self.type_embed = nn.Embedding(cfg.num_agent_types, cfg.d_model)
        self.previous = PreviousToken(cfg) if cfg.prev_token else None
        self.dt = cfg.dt

    def forward(self, state: Tensor, size: Tensor, agent_type: Tensor, valid: Tensor) -> Tensor:
        """state [B, N, F, 4], size [B, N, 3], agent_type [B, N], valid [B, N, F] -> [B, N, F, D]."""
        features = agent_features(state, size, valid, self.dt)  # [B, N, F, 7]
        scalars = features if not self.leader else torch.cat(
            (features, leader_features(state, size, valid, features[..., _ACCELERATION])), dim=-1)  # [B, N, F, 11]
        out = self.mlp(fourier_features(scalars, self.frequencies, self.scales))
        out = out + self.type_embed(agent_type)[:, :, None, :]
        return out if self.previous is None else out + self.previous(features)


class SubgraphLayer(nn.Module):
    """VectorNet subgraph layer: per-vector MLP, concatenated with its max-pool over the polyline."""

    def __init__(self, d_model: int) -> None:
        super().__init__()
        self.mlp = mlp(d_model, d_model, d_model // 2, norm_input=True)

    def forward(self, x: Tensor) -> Tensor:
        """x [B, K, V, D] -> [B, K, V, D]."""
        h = self.mlp(x)  # [B, K, V, D/2]
        return torch.cat((h, h.amax(dim=-2, keepdim=True).expand_as(h)), dim=-1)


class MapEncoder(nn.Module):
    """Polyline tokens: subgraph over local-frame segments + type embedding + attribute MLP."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.vector_in = nn.Linear(VECTOR_FEATURES, cfg.d_model)
        self.subgraph = nn.ModuleList(SubgraphLayer(cfg.d_model) for _ in range(cfg.map_subgraph_layers))
        self.type_embed = nn.Embedding(cfg.num_map_types, cfg.d_model)
        self.attr_mlp = mlp(cfg.map_attr_dim, cfg.d_model, cfg.d_model) if cfg.map_attr_dim else None

    def forward(self, points: Tensor, map_type: Tensor, attr: Tensor) -> Tensor:
        """points [B, K, P, 2] (local frame), map_type [B, K], attr [B, K, A] -> [B, K, D]."""
        h = self.vector_in(torch.cat((points[:, :, :-1], points[:, :, 1:]), dim=-1))  # [B, K, P-1, D]
        for layer in self.subgraph:
            h = layer(h)
        tokens = h.amax(dim=-2) + self.type_embed(map_type)  # [B, K, D]
        return tokens if self.attr_mlp is None else tokens + self.attr_mlp(attr)
