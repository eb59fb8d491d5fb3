"""Token-classification metrics over valid (agent, frame) pairs."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor


def masked_cross_entropy(logits: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
    """Mean CE over entries with ``target >= 0``. logits [..., C], target [...] → (loss, count)."""
    keep = target >= 0
    count = keep.sum()
    if count == 0:
        return logits.sum() * 0.0, count
    return F.cross_entropy(logits[keep], target[keep]), count


def topk_accuracy(logits: Tensor, target: Tensor, k: int) -> Tensor:
    """Share of entries with ``target >= 0`` whose target is among the top-k logits."""
    keep = target >= 0
    if not keep.any():
        return logits.new_zeros(())
    top = logits[keep].topk(min(k, logits.shape[-1]), dim=-1).indices  # [M, k]
    return (top == target[keep][:, None]).any(-1).float().mean()
