"""RoPE attention blocks (pre-norm, residual, FFN): spatial over poses, and causal temporal with a KV cache."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from arma.models.cache import KVCache
from arma.models.config import ModelConfig
from arma.models.layers import FeedForward, masked_softmax
from arma.models.rope import PairGeometry, pose_scores, rope_1d, rope_heading


class _Projections(nn.Module):
    """Query / key / value / output projections, with head splitting and merging."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.heads, self.head_dim = cfg.num_heads, cfg.head_dim
        self.q, self.k, self.v, self.out = (nn.Linear(cfg.d_model, cfg.d_model) for _ in range(4))

    def split(self, x: Tensor) -> Tensor:
        """[..., L, D] -> [..., H, L, d]."""
        return x.unflatten(-1, (self.heads, self.head_dim)).transpose(-2, -3)

    def qkv(self, queries: Tensor, keys: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Projected, head-split q [..., H, Q, d] from queries and k, v [..., H, K, d] from keys."""
        return self.split(self.q(queries)), self.split(self.k(keys)), self.split(self.v(keys))

    def merge(self, x: Tensor) -> Tensor:
        """[..., H, L, d] -> [..., L, D] through the output projection."""
        return self.out(x.transpose(-2, -3).flatten(-2))


class PoseAttentionBlock(nn.Module):
    """Self- or cross-attention whose logits depend on the key's pose relative to the query (App. B.3)."""

    def __init__(self, cfg: ModelConfig, cross: bool) -> None:
        super().__init__()
        self.proj = _Projections(cfg)
        self.norm_q = nn.LayerNorm(cfg.d_model)
        self.norm_kv = nn.LayerNorm(cfg.d_model) if cross else None
        self.drop = nn.Dropout(cfg.dropout)
        self.ffn = FeedForward(cfg.d_model, cfg.ffn_mult, cfg.dropout)
        self.position_heads = cfg.num_position_heads

    def forward(self, x: Tensor, geometry: PairGeometry, key_mask: Tensor, context: Tensor | None = None) -> Tensor:
        """x [..., Q, D] reads context [..., K, D] (x itself if None) through ``geometry`` of the pair.

        key_mask [..., K] bool (True = attend). Returns [..., Q, D].
        """
        q_in = self.norm_q(x)
        if context is None:
            kv_in = q_in
        elif self.norm_kv is None:
            raise ValueError("a self-attention PoseAttentionBlock takes no context")
        else:
            kv_in = self.norm_kv(context)
        q, k, v = self.proj.qkv(q_in, kv_in)  # [..., H, Q | K, d]
        return self.ffn(x + self._attend(q, k, v, geometry, key_mask))

    def key_values(self, context: Tensor, heading: Tensor) -> Tensor:
        """Cross-attention keys and values of context [..., K, D], concatenated -> [..., K, 2D].

        The heading heads' keys come rotated by ``heading`` (rad, broadcastable to context's leading dims):
        directional RoPE applied once here, for a :class:`PairGeometry` without key headings to read as is.
        """
        if self.norm_kv is None:
            raise ValueError("a self-attention PoseAttentionBlock takes no context")
        kv_in = self.norm_kv(context)
        k = self.proj.k(kv_in)  # [..., K, D], head h in dims [h d, (h + 1) d)
        if self.position_heads < self.proj.heads:
            split = self.position_heads * self.proj.head_dim
            by_heading = k[..., split:].unflatten(-1, (-1, self.proj.head_dim))  # [..., K, H - Hp, d]
            k = torch.cat((k[..., :split], rope_heading(by_heading, heading[..., None]).flatten(-2)), dim=-1)
        return torch.cat((k, self.proj.v(kv_in)), dim=-1)

    def forward_kv(self, x: Tensor, geometry: PairGeometry, key_mask: Tensor, key_values: Tensor) -> Tensor:
        """:meth:`forward` with the context's keys and values given: key_values [..., K, 2D] (rows of
        :meth:`key_values`), key_mask [..., K]. x [..., Q, D] -> [..., Q, D]."""
        k, v = (self.proj.split(part) for part in key_values.chunk(2, dim=-1))  # [..., H, K, d]
        q = self.proj.split(self.proj.q(self.norm_q(x)))  # [..., H, Q, d]
        return self.ffn(x + self._attend(q, k, v, geometry, key_mask))

    def forward_gathered(self, x: Tensor, geometry: PairGeometry, key_mask: Tensor, key_values: Tensor) -> Tensor:
        """Cross-attention where every query reads its own k keys: x [..., Q, D], key_values [..., Q, k, 2D]
        (rows of :meth:`key_values`), key_mask [..., Q, k] bool; ``geometry`` is of queries [..., Q, 1, 3]
        reading their keys [..., Q, k, 3], so the pairwise work is Q × k. Returns [..., Q, D].
        """
        return self.forward_kv(x[..., None, :], geometry, key_mask, key_values).squeeze(-2)

    def _attend(self, q: Tensor, k: Tensor, v: Tensor, geometry: PairGeometry, key_mask: Tensor) -> Tensor:
        """Attention output through the output projection. q [..., H, Q, d], k / v [..., H, K, d] -> [..., Q, D]."""
        logits = pose_scores(q, k, geometry, self.position_heads) / math.sqrt(q.shape[-1])  # [..., H, Q, K]
        weights = self.drop(masked_softmax(logits, key_mask[..., None, None, :]))
        return self.drop(self.proj.merge(weights @ v))


class CausalTimeBlock(nn.Module):
    """Causal self-attention along time with 1D time RoPE; full-window or one frame at a time (KV cache)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.proj = _Projections(cfg)
        self.norm = nn.LayerNorm(cfg.d_model)
        self.drop = nn.Dropout(cfg.dropout)
        self.ffn = FeedForward(cfg.d_model, cfg.ffn_mult, cfg.dropout)
        self.base = cfg.rope_time_base

    def _qkv(self, x: Tensor, frames: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """x [M, F, D], frames [F] -> rotated q, k and v [M, H, F, d]."""
        h = self.norm(x)
        q, k, v = self.proj.qkv(h, h)
        return rope_1d(q, frames, self.base), rope_1d(k, frames, self.base), v

    def _attend(self, x: Tensor, q: Tensor, k: Tensor, v: Tensor, mask: Tensor) -> Tensor:
        """Residual attention + FFN. q [M, H, F, d], k / v [M, H, S, d], mask [M, 1, F, S]."""
        weights = self.drop(masked_softmax(q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1]), mask))
        return self.ffn(x + self.drop(self.proj.merge(weights @ v)))

    def forward(self, x: Tensor, valid: Tensor, cache: KVCache | None = None) -> Tensor:
        """Frames ``cache.length`` .. + F of M sequences. x [M, F, D], valid [M, F] -> [M, F, D].

        Without a cache the frames are 0 .. F-1; with one, they follow the cached frames and are appended.
        """
        start = 0 if cache is None else cache.length
        frames = torch.arange(start, start + x.shape[1], device=x.device)  # [F]
        q, k, v = self._qkv(x, frames)
        if cache is not None:
            cache.append(k, v, valid)
            k, v, valid = cache.view()  # [M, H, S, d], [M, S]
        causal = torch.arange(k.shape[2], device=x.device)[None, :] <= frames[:, None]  # [F, S]
        return self._attend(x, q, k, v, (causal[None] & valid[:, None, :])[:, None])
