"""Token sampling from logits: temperature, top-k, top-p (nucleus), by inverse CDF of given uniforms.

Drawing the uniforms apart from the logits makes two rollouts with the same generator pick the same
tokens whenever their logits agree to numerical precision (cached vs full recompute).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from arma.utils.errors import UserError

KEY_PREFIX = "sampling"


@dataclass(frozen=True)
class SamplingConfig:
    """``temperature`` 0 = greedy; ``top_k`` 0 = all classes; ``top_p`` 1 = no nucleus cut; ``guidance`` w > 0:
    meta-action guidance of the token logits, l + w (l - l_keep_lane) (0 = none; the engine applies it)."""

    temperature: float = 1.0
    top_k: int = 0
    top_p: float = 1.0
    guidance: float = 0.0

    def __post_init__(self) -> None:
        if self.temperature < 0:
            raise UserError(f"{KEY_PREFIX}.temperature={self.temperature}: must be >= 0")
        if self.top_k < 0:
            raise UserError(f"{KEY_PREFIX}.top_k={self.top_k}: must be >= 0")
        if not 0.0 < self.top_p <= 1.0:
            raise UserError(f"{KEY_PREFIX}.top_p={self.top_p}: must be in (0, 1]")
        if self.guidance < 0:
            raise UserError(f"{KEY_PREFIX}.guidance={self.guidance}: must be >= 0")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> SamplingConfig:
        """From a config dict (unknown keys rejected, naming them)."""
        values = dict(values or {})
        unknown = sorted(set(values) - {"temperature", "top_k", "top_p", "guidance"})
        if unknown:
            raise UserError(f"{KEY_PREFIX}.{unknown[0]}: unknown key")
        return cls(**values)


def filter_logits(logits: Tensor, cfg: SamplingConfig) -> Tensor:
    """Temperature-scaled logits with classes outside top-k / top-p set to -inf. logits [..., C]."""
    scaled = logits / cfg.temperature
    if 0 < cfg.top_k < logits.shape[-1]:
        kth = scaled.topk(cfg.top_k, dim=-1).values[..., -1:]  # [..., 1]
        scaled = scaled.masked_fill(scaled < kth, float("-inf"))
    if cfg.top_p < 1.0:
        sorted_logits, order = scaled.sort(dim=-1, descending=True)
        mass_before = sorted_logits.softmax(dim=-1).cumsum(dim=-1) - sorted_logits.softmax(dim=-1)
        drop = torch.zeros_like(scaled, dtype=torch.bool).scatter(-1, order, mass_before >= cfg.top_p)
        scaled = scaled.masked_fill(drop, float("-inf"))
    return scaled


def sample_tokens(logits: Tensor, cfg: SamplingConfig, uniform: Tensor) -> Tensor:
    """Class per row by inverse CDF of ``uniform`` [...] in [0, 1). logits [..., C] -> long [...]."""
    if cfg.temperature == 0:
        return logits.argmax(dim=-1)
    cdf = filter_logits(logits, cfg).softmax(dim=-1).cumsum(dim=-1)  # [..., C]
    target = (uniform.to(cdf.dtype) * cdf[..., -1])[..., None]
    index = torch.searchsorted(cdf.contiguous(), target.contiguous(), right=True)[..., 0]
    return index.clamp_max(logits.shape[-1] - 1)


def draw_uniform(shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device) -> Tensor:
    """Uniforms in [0, 1) from ``generator`` (float64 so ties are practically impossible)."""
    return torch.rand(shape, generator=generator, dtype=torch.float64, device=device)
