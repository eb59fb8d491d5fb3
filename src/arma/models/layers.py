"""Small shared layers: pre-norm feed-forward, MLP head, masked softmax."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class FeedForward(nn.Module):
    """Pre-norm residual FFN: x + W2 GELU(W1 LN(x))."""

    def __init__(self, d_model: int, mult: int, dropout: float) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(d_model), nn.Linear(d_model, mult * d_model), nn.GELU(),
                                 nn.Dropout(dropout), nn.Linear(mult * d_model, d_model), nn.Dropout(dropout))

    def forward(self, x: Tensor) -> Tensor:
        """x [..., D] -> [..., D]."""
        return x + self.net(x)


def mlp(d_in: int, d_hidden: int, d_out: int, norm_input: bool = False) -> nn.Sequential:
    """Two-layer GELU MLP, optionally layer-normalising its input."""
    first = [nn.LayerNorm(d_in)] if norm_input else []
    return nn.Sequential(*first, nn.Linear(d_in, d_hidden), nn.GELU(), nn.Linear(d_hidden, d_out))


def masked_softmax(logits: Tensor, mask: Tensor) -> Tensor:
    """Softmax over the last dim where ``mask`` (bool, broadcastable) is True; rows with no key give 0."""
    logits = logits.masked_fill(~mask, torch.finfo(logits.dtype).min)
    return logits.softmax(dim=-1) * mask
