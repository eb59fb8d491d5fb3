"""Environment fusion (paper Eq. 2a-c) ×L_env: agent↔agent and agent→map per frame, map↔map once."""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor, nn

from arma.models.attention import PoseAttentionBlock
from arma.models.config import ModelConfig
from arma.models.rope import PairGeometry, pair_geometry


@dataclass
class MapContext:
    """Frame-independent map side of the fusion, computed once per scene."""

    pose: Tensor  # [B, K, 3]
    mask: Tensor  # [B, K] bool
    # L_env × [B, K, S, 2D]: agent→map keys | values of every map token (after that layer's map↔map attention)
    # under every signal state, so a frame gathers its rows (its k nearest per agent with model.map_neighbors)
    # instead of projecting the tokens again; the heading heads' keys come rotated by their token's heading
    signal_kv: list[Tensor]

    def table_rows(self, scene: Tensor, token: Tensor, state: Tensor) -> Tensor:
        """Rows of the flattened ``signal_kv`` tables for map token ``token`` of scene ``scene`` under signal state
        ``state`` (long tensors broadcastable to one shape) -> that shape."""
        tokens, states = self.signal_kv[0].shape[1:3]
        return (scene * tokens + token) * states + state

    def key_values(self, layer: int, rows: Tensor) -> Tensor:
        """Keys | values of layer ``layer`` at ``rows`` (from :meth:`table_rows`) -> [*rows.shape, 2D]."""
        table = self.signal_kv[layer]
        return table.flatten(0, 2).index_select(0, rows.flatten()).view(*rows.shape, table.shape[-1])

    def repeat_scenes(self, repeats: int) -> MapContext:
        """Each scene repeated ``repeats`` times in a row along B."""
        return MapContext(pose=self.pose.repeat_interleave(repeats, dim=0),
                          mask=self.mask.repeat_interleave(repeats, dim=0),
                          signal_kv=[x.repeat_interleave(repeats, dim=0) for x in self.signal_kv])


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

    def geometry(self, query_pose: Tensor, key_pose: Tensor, keys_rotated: bool = False) -> PairGeometry:
        """RoPE geometry of queries at [..., Q, 3] reading keys at [..., K, 3], shared by all layers
        (``keys_rotated``: keys whose heading heads come rotated already, the map tables')."""
        geometry = pair_geometry(query_pose, key_pose, self.cfg.head_dim, self.cfg.rope_position_base,
                                 self.cfg.num_position_heads)
        return replace(geometry, key_heading=None) if keys_rotated else geometry

    def encode_map(self, tokens: Tensor, pose: Tensor, mask: Tensor) -> MapContext:
        """Map↔map attention of every layer. tokens [B, K, D], pose [B, K, 3], mask [B, K]."""
        geometry = self.geometry(pose, pose)
        signal_kv = []
        for layer in self.layers:
            tokens = layer.map_self(tokens, geometry, mask)
            # token + signal embedding, as the frames see them, under every state: a frame gathers its rows
            signal_kv.append(layer.agent_map.key_values(tokens[:, :, None] + layer.signal_embed.weight,
                                                        pose[:, :, None, 2]))  # [B, K, S, 2D]
        return MapContext(pose=pose, mask=mask, signal_kv=signal_kv)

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
        among_agents = self.geometry(agent_pose, agent_pose)
        if self.cfg.map_neighbors > 0:
            return self._fuse_nearest(h, agent_pose, agent_keys, among_agents, signal, ctx)
        map_pose = ctx.pose[:, None].expand(batch, frames, *ctx.pose.shape[1:]).flatten(0, 1)  # [B*F, K, 3]
        map_keys = ctx.mask[:, None].expand(batch, frames, ctx.mask.shape[1]).flatten(0, 1)  # [B*F, K]
        agents_to_map = self.geometry(agent_pose, map_pose, keys_rotated=True)
        scene = torch.arange(batch, device=h.device)[:, None, None]  # [B, 1, 1]
        token = torch.arange(signal.shape[-1], device=h.device)  # [K]
        rows = ctx.table_rows(scene, token, signal).flatten(0, 1)  # [B*F, K]
        for i, layer in enumerate(self.layers):
            h = layer.agent_self(h, among_agents, agent_keys)
            h = layer.agent_map.forward_kv(h, agents_to_map, map_keys, ctx.key_values(i, rows))  # keys [B*F, K, 2D]
        return h.unflatten(0, (batch, frames)).transpose(1, 2)

    def _fuse_nearest(self, h: Tensor, agent_pose: Tensor, agent_keys: Tensor, among_agents: PairGeometry,
                      signal: Tensor, ctx: MapContext) -> Tensor:
        """:meth:`_fuse` with each agent-frame reading its ``model.map_neighbors`` nearest real map tokens only.

        h [B*F, N, D], agent_pose [B*F, N, 3], agent_keys [B*F, N], signal [B, F, K] -> [B, N, F, D].
        """
        batch, frames, _ = signal.shape
        scene = torch.arange(batch, device=h.device).repeat_interleave(frames)  # [B*F]
        map_pose = ctx.pose[scene]  # [B*F, K, 3]
        index, near_keys = nearest_map_tokens(agent_pose, map_pose, ctx.mask[scene], self.cfg.map_neighbors)
        agents_to_map = self.geometry(agent_pose[..., None, :], gather_rows(map_pose, index),
                                      keys_rotated=True)  # [B*F, N, 1 | k]
        state = signal.flatten(0, 1).gather(1, index.flatten(1)).view_as(index)  # [B*F, N, k] its signal
        rows = ctx.table_rows(scene[:, None, None], index, state)  # [B*F, N, k]
        for i, layer in enumerate(self.layers):
            h = layer.agent_self(h, among_agents, agent_keys)
            h = layer.agent_map.forward_gathered(h, agents_to_map, near_keys, ctx.key_values(i, rows))  # [.., k, 2D]
        return h.unflatten(0, (batch, frames)).transpose(1, 2)


TIE_BREAK = 1e-12  # m², per map token index: orders tokens at exactly the same distance (nearest_map_tokens)


def gather_rows(source: Tensor, index: Tensor) -> Tensor:
    """source [M, K, C], index [M, Q, k] (long, into K) -> [M, Q, k, C]."""
    rows, width = source.shape[-2:]
    offset = torch.arange(source.shape[0], device=index.device)[:, None, None] * rows  # [M, 1, 1]
    return source.reshape(-1, width).index_select(0, (index + offset).flatten()).view(*index.shape, width)


def nearest_map_tokens(agent_pose: Tensor, map_pose: Tensor, map_keys: Tensor,
                       count: int) -> tuple[Tensor, Tensor]:
    """The ``count`` real map tokens nearest (Euclidean x, y) to every agent, and which slots are real.

    agent_pose [M, N, 3], map_pose [M, K, 3], map_keys [M, K] bool -> index [M, N, k] long into K and mask
    [M, N, k] bool, k = min(count, K); where fewer than k tokens are real the extra slots are masked.
    Distances are SE(2)-invariant, so the selection is too. Tokens at the same distance are taken in token order:
    ``topk`` picks among exact ties at the k-th place by the size of K, so the distances get a ramp of
    ``TIE_BREAK`` per token index (in float64, far below a float32 distance's resolution) that makes them unique;
    the selection, and so T_env, does not depend on how far a batch pads the map.
    """
    with torch.no_grad():
        dist = (agent_pose[..., :, None, :2] - map_pose[..., None, :, :2]).square().sum(-1)  # [M, N, K]
        ramp = torch.arange(dist.shape[-1], device=dist.device, dtype=torch.float64) * TIE_BREAK  # [K]
        dist = (dist.double() + ramp).masked_fill(~map_keys[..., None, :], float("inf"))
        near, index = dist.topk(min(count, dist.shape[-1]), dim=-1, largest=False, sorted=True)
    return index, torch.isfinite(near)

