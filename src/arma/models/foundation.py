"""The foundation trajectory generation model (paper §4.1): tokens -> environment fusion -> history -> d_a logits."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor, nn

from arma.models.batch import POSE_DIMS, ModelBatch
from arma.models.cache import KVCache
from arma.models.config import ModelConfig, model_config
from arma.models.encoders import AgentEncoder, MapEncoder
from arma.models.fusion import EnvironmentFusion, MapContext
from arma.models.layers import mlp
from arma.models.temporal import TemporalStack

ENV_MODULES = ("agent_encoder", "map_encoder", "fusion")  # what T_env (encode_env) is computed by


class FoundationModel(nn.Module):
    """Causal in time: the logits at frame t (for token a_t, state t -> t+1) read frames <= t only."""

    def __init__(self, cfg: ModelConfig | Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.cfg = model_config(cfg)
        self.agent_encoder = AgentEncoder(self.cfg)
        self.map_encoder = MapEncoder(self.cfg)
        self.fusion = EnvironmentFusion(self.cfg)
        self.history = TemporalStack(self.cfg, self.cfg.num_time_layers)
        self.head = mlp(self.cfg.d_model, self.cfg.ffn_mult * self.cfg.d_model, self.cfg.d_a, norm_input=True)

    def env_modules(self) -> list[nn.Module]:
        """The submodules T_env depends on (everything before the temporal layers)."""
        return [self.get_submodule(name) for name in ENV_MODULES]

    def encode_map(self, batch: ModelBatch) -> MapContext:
        """Map tokens and their map↔map fusion, once per scene."""
        real = batch.map_mask  # [B, K]
        points = _zero_where_not(batch.map_points, real[..., None, None])  # padding may hold NaN
        tokens = self.map_encoder(points, batch.map_type, _zero_where_not(batch.map_attr, real[..., None]))
        return self.fusion.encode_map(_zero_where_not(tokens, real[..., None]),
                                      _zero_where_not(batch.map_pose, real[..., None]), real)

    def encode_frames(self, batch: ModelBatch, start: int, stop: int, ctx: MapContext | None = None) -> Tensor:
        """T_env of frames [start, stop) -> [B, N, stop - start, D] (reads frame start - 1 for differences, and
        further back for ``model.prev_token_lags``)."""
        ctx = self.encode_map(batch) if ctx is None else ctx
        first = max(start - self.cfg.frames_before, 0)
        keys = batch.agent_keys()[:, :, first:stop]  # [B, N, F + skip]
        state = _zero_where_not(batch.agent_state[:, :, first:stop], keys[..., None])  # invalid may hold NaN
        size = _zero_where_not(batch.agent_size, batch.agent_mask[..., None])
        skip = start - first  # frames read before start (finite differences, earlier tokens)
        tokens = self.agent_encoder(state, size, batch.agent_type, keys)[:, :, skip:]  # [B, N, F, D]
        return self.fusion(tokens, state[:, :, skip:, :POSE_DIMS], keys[:, :, skip:],
                           batch.map_signal[:, start:stop], ctx)

    def encode_env(self, batch: ModelBatch, ctx: MapContext | None = None) -> Tensor:
        """T_env of the whole window -> [B, N, T, D]."""
        return self.encode_frames(batch, 0, batch.num_frames, ctx)

    def decode_history(self, env: Tensor, injections: list[Tensor] | None = None, valid: Tensor | None = None,
                       cache: list[KVCache] | None = None, last: bool = False) -> Tensor:
        """Attn4 + MLP head. env [B, N, F, D], injections L_time + 1 × [B, N, F, D], valid [B, N, F].

        Returns logits [B, N, F, d_a] (``last``: of the last frame only, [B, N, 1, d_a]); with ``cache`` the F
        frames continue the cached ones.
        """
        valid = env.new_ones(env.shape[:3], dtype=bool) if valid is None else valid
        hidden = self.history(env, valid, injections, cache)  # [B, N, F, D]
        return self.head(hidden[:, :, -1:] if last else hidden)

    def new_cache(self, batch: int, agents: int, like: Tensor) -> list[KVCache]:
        """Empty KV caches of the temporal layers for B * N agents."""
        return self.history.new_cache(batch * agents, like)

    def forward(self, batch: ModelBatch, injections: list[Tensor] | None = None) -> Tensor:
        """Teacher-forced logits of the whole window -> [B, N, T, d_a]."""
        return self.decode_history(self.encode_env(batch), injections, batch.agent_keys())


def _zero_where_not(x: Tensor, keep: Tensor) -> Tensor:
    """``x`` with entries outside ``keep`` (bool, broadcastable) set to 0, NaN padding included."""
    return torch.where(keep, x, torch.zeros((), dtype=x.dtype, device=x.device))
