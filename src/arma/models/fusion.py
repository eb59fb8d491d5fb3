"""Environment fusion (paper Eq. 2a-c) ×L_env: agent↔agent and agent→map per frame, map↔map once."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from arma.models.attention import PoseAttentionBlock
from arma.models.config import ModelConfig
from arma.models.rope import PairGeometry, pair_geometry


@dataclass
class MapContext:
    """Frame-independent map side of the fusion, computed once per scene."""

    layers: list[Tensor]  # L_env × [B, K, D]: tokens after each layer's map↔map attention
    pose: Tensor  # [B, K, 3]
    mask: Tensor  # [B, K] bool

    def repeat_scenes(self, repeats: int) -> MapContext:
        """Each scene repeated ``repeats`` times in a row along B."""
        return MapContext(layers=[x.repeat_interleave(repeats, dim=0) for x in self.layers],
                          pose=self.pose.repeat_interleave(repeats, dim=0),
                          mask=self.mask.repeat_interleave(repeats, dim=0))


class FusionLayer(nn.Module):
    """One round: agent↔agent self-attention, map↔map self-attention, agent→map cross-attention."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.agent_self = PoseAttentionBlock(cfg, cross=False)
        self.map_self = PoseAttentionBlock(cfg, cross=False)
        self.agent_map = PoseAttentionBlock(cfg, cross=True)
        self.signal_embed = nn.Embedding(cfg.num_signal_states, cfg.d_model)


class EnvironmentFusion(nn.Module):
    """Stack of :class:`FusionLayer`; traffic lights enter as a per-frame embedding on the map keys/values."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.layers = nn.ModuleList(FusionLayer(cfg) for _ in range(cfg.num_env_layers))
        self.chunk = cfg.env_frame_chunk
        self.cfg = cfg

    def geometry(self, query_pose: Tensor, key_pose: Tensor) -> PairGeometry:
        """RoPE geometry of queries at [..., Q, 3] reading keys at [..., K, 3], shared by all layers."""
        return pair_geometry(query_pose, key_pose, self.cfg.head_dim, self.cfg.rope_position_base,
                             self.cfg.num_position_heads)

    def encode_map(self, tokens: Tensor, pose: Tensor, mask: Tensor) -> MapContext:
        """Map↔map attention of every layer. tokens [B, K, D], pose [B, K, 3], mask [B, K]."""
        layers = []
        geometry = self.geometry(pose, pose)
        for layer in self.layers:
            tokens = layer.map_self(tokens, geometry, mask)
            layers.append(tokens)
        return MapContext(layers=layers, pose=pose, mask=mask)

    def forward(self, agents: Tensor, pose: Tensor, keys: Tensor, signal: Tensor, ctx: MapContext) -> Tensor:
        """agents [B, N, F, D] at pose [B, N, F, 3], keys [B, N, F] bool, signal [B, F, K] -> [B, N, F, D]."""
        frames = agents.shape[2]
        step = self.chunk or frames
        parts = [self._fuse(agents[:, :, s:s + step], pose[:, :, s:s + step], keys[:, :, s:s + step],
                            signal[:, s:s + step], ctx) for s in range(0, frames, step)]
        return torch.cat(parts, dim=2)

    def _fuse(self, agents: Tensor, pose: Tensor, keys: Tensor, signal: Tensor, ctx: MapContext) -> Tensor:
        """One chunk of frames, each frame its own attention problem."""
        batch, _, frames, _ = agents.shape
        h = agents.transpose(1, 2).flatten(0, 1)  # [B*F, N, D]
        agent_pose = pose.transpose(1, 2).flatten(0, 1)  # [B*F, N, 3]
        agent_keys = keys.transpose(1, 2).flatten(0, 1)  # [B*F, N]
        map_pose = ctx.pose[:, None].expand(batch, frames, *ctx.pose.shape[1:]).flatten(0, 1)  # [B*F, K, 3]
        map_keys = ctx.mask[:, None].expand(batch, frames, ctx.mask.shape[1]).flatten(0, 1)  # [B*F, K]
        among_agents = self.geometry(agent_pose, agent_pose)
        agents_to_map = self.geometry(agent_pose, map_pose)
        for layer, map_tokens in zip(self.layers, ctx.layers, strict=True):
            h = layer.agent_self(h, among_agents, agent_keys)
            context = (map_tokens[:, None] + layer.signal_embed(signal)).flatten(0, 1)  # [B*F, K, D]
            h = layer.agent_map(h, agents_to_map, map_keys, context)
        return h.unflatten(0, (batch, frames)).transpose(1, 2)

