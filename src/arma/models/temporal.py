"""A stack of causal temporal layers per agent, with optional additive injections (paper §4.3)."""

from __future__ import annotations

from torch import Tensor, nn

from arma.models.attention import CausalTimeBlock
from arma.models.cache import KVCache
from arma.models.config import ModelConfig


class TemporalStack(nn.Module):
    """L causal time layers; ``injections[l]`` is added to layer l's input, ``injections[L]`` to the output."""

    def __init__(self, cfg: ModelConfig, num_layers: int) -> None:
        super().__init__()
        self.layers = nn.ModuleList(CausalTimeBlock(cfg) for _ in range(num_layers))
        self.cfg = cfg

    def new_cache(self, rows: int, like: Tensor) -> list[KVCache]:
        """One empty cache per layer for ``rows`` = B * N sequences of up to ``model.max_frames`` frames."""
        return [KVCache.empty(rows, self.cfg.num_heads, self.cfg.head_dim, self.cfg.max_frames, like)
                for _ in self.layers]

    def forward(self, x: Tensor, valid: Tensor, injections: list[Tensor] | None = None,
                cache: list[KVCache] | None = None) -> Tensor:
        """x [B, N, F, D], valid [B, N, F]; each injection [B, N, F, D] (len L + 1). Returns [B, N, F, D].

        Without ``cache`` F is the whole window from frame 0; with it, F new frames are appended.
        """
        if injections is not None and len(injections) != len(self.layers) + 1:
            raise ValueError(f"expected {len(self.layers) + 1} injections (L_time + 1), got {len(injections)}")
        batch, agents = x.shape[:2]
        h = x.flatten(0, 1)  # [B*N, F, D]
        mask = valid.flatten(0, 1)  # [B*N, F]
        for i, layer in enumerate(self.layers):
            if injections is not None:
                h = h + injections[i].flatten(0, 1)
            h = layer(h, mask, None if cache is None else cache[i])
        if injections is not None:
            h = h + injections[-1].flatten(0, 1)
        return h.unflatten(0, (batch, agents))
