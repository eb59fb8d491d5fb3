"""Meta-action prediction (paper §4.2, Attn5) and injection (§4.3) modules, separate from the foundation."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor, nn

from arma.labels.meta_action import MetaAction
from arma.models.cache import KVCache
from arma.models.config import ModelConfig, model_config
from arma.models.layers import mlp
from arma.models.temporal import TemporalStack


def embedding_index(meta: Tensor, num_classes: int) -> Tensor:
    """Meta-action labels with -1 (ignore / none) mapped to the zero padding row ``num_classes``."""
    return torch.where(meta < 0, torch.full_like(meta, num_classes), meta)


def as_keep_lane(meta: Tensor) -> Tensor:
    """Every labelled frame keep lane, -1 (none) kept: the reference of the control signal and of guidance.
    meta [...] long -> [...]."""
    return torch.where(meta >= 0, torch.full_like(meta, int(MetaAction.KEEP_LANE)), meta)


def interval_injection(long_label: Tensor, frames: int, current: int) -> Tensor:
    """A long-interval label held over frames >= current, -1 before. long_label [B, N] -> [B, N, frames]."""
    future = torch.arange(frames, device=long_label.device) >= current  # [T]
    return torch.where(future, long_label[..., None], torch.full_like(long_label[..., None], -1))


def meta_embedding(cfg: ModelConfig) -> nn.Embedding:
    """d_c classes plus a zero row for 'no meta-action'."""
    return nn.Embedding(cfg.d_c + 1, cfg.d_model, padding_idx=cfg.d_c)


class MetaActionPredictor(nn.Module):
    """T_env + shift(Embed_1(C)) -> causal temporal layers -> FFN -> d_c logits."""

    def __init__(self, cfg: ModelConfig | Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.cfg = model_config(cfg)
        self.embed = meta_embedding(self.cfg) if self.cfg.hist_ma else None
        self.history = TemporalStack(self.cfg, self.cfg.num_meta_layers)
        self.head = mlp(self.cfg.d_model, self.cfg.ffn_mult * self.cfg.d_model, self.cfg.d_c, norm_input=True)

    def forward(self, env: Tensor, meta: Tensor | None, valid: Tensor, cache: list[KVCache] | None = None) -> Tensor:
        """Frames 0 .. F-1. env [B, N, F, D], meta [B, N, F] labels c_t, valid [B, N, F] -> [B, N, F, d_c].

        Frame t reads c_{<t} only (the shift); ``meta`` is unused when ``model.hist_ma`` is false. An empty
        ``cache`` is filled with these frames, for :meth:`step` to continue.
        """
        past = None if meta is None else torch.cat((torch.full_like(meta[:, :, :1], -1), meta[:, :, :-1]), dim=2)
        return self._decode(env, past, valid, cache)

    def step(self, env: Tensor, previous: Tensor | None, valid: Tensor, cache: list[KVCache]) -> Tensor:
        """The frame after the cached ones. env [B, N, 1, D], previous [B, N] = c_{t-1}, valid [B, N, 1]."""
        return self._decode(env, None if previous is None else previous[:, :, None], valid, cache)

    def _decode(self, env: Tensor, past: Tensor | None, valid: Tensor, cache: list[KVCache] | None) -> Tensor:
        """env + Embed_1(past) -> Attn5 -> FFN. past [B, N, F] = c_{t-1} of each frame (-1 = none)."""
        if self.embed is not None:
            if past is None:
                raise ValueError("model.hist_ma=true needs the past meta-actions")
            env = env + self.embed(embedding_index(past, self.cfg.d_c))  # [B, N, F, D]
        return self.head(self.history(env, valid, None, cache))

    def new_cache(self, batch: int, agents: int, like: Tensor) -> list[KVCache]:
        """Empty KV caches of the temporal layers for B * N agents."""
        return self.history.new_cache(batch * agents, like)


class MetaActionInjector(nn.Module):
    """L_time + 1 tables Embed_{l+1}(C): one injection per Attn4 layer input plus one before the head.

    The tables start at zero, so a staged model starts out exactly as its foundation.
    """

    def __init__(self, cfg: ModelConfig | Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.cfg = model_config(cfg)
        self.tables = nn.ModuleList(meta_embedding(self.cfg) for _ in range(self.cfg.num_time_layers + 1))
        for table in self.tables:
            nn.init.zeros_(table.weight)

    def forward(self, meta: Tensor) -> list[Tensor]:
        """meta [B, N, F] (c_t of each frame, -1 = none) -> L_time + 1 × [B, N, F, D]."""
        index = embedding_index(meta, self.cfg.d_c)
        return [table(index) for table in self.tables]
