"""Key/value cache of one causal temporal layer: past frames' rotated keys and values, appended a frame at a time."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class KVCache:
    """Preallocated keys / values of ``capacity`` frames for M sequences (one per agent); ``length`` used."""

    key: Tensor  # [M, H, capacity, d] (already rotated by their frame's time RoPE)
    value: Tensor  # [M, H, capacity, d]
    valid: Tensor  # [M, capacity] bool
    length: int = 0

    @classmethod
    def empty(cls, rows: int, heads: int, head_dim: int, capacity: int, like: Tensor) -> KVCache:
        """An empty cache with the dtype / device of ``like``."""
        kv = like.new_zeros(rows, heads, capacity, head_dim)
        return cls(key=kv, value=kv.clone(), valid=torch.zeros(rows, capacity, dtype=torch.bool,
                                                                  device=like.device))

    def append(self, key: Tensor, value: Tensor, valid: Tensor) -> None:
        """Store F new frames. key / value [M, H, F, d], valid [M, F]."""
        frames = key.shape[2]
        end = self.length + frames
        if end > self.key.shape[2]:
            raise IndexError(f"KV cache holds {self.key.shape[2]} frames (model.max_frames); frame {end - 1} asked")
        self.key[:, :, self.length:end] = key
        self.value[:, :, self.length:end] = value
        self.valid[:, self.length:end] = valid
        self.length = end

    def view(self) -> tuple[Tensor, Tensor, Tensor]:
        """The stored frames: key, value [M, H, length, d], valid [M, length]."""
        return self.key[:, :, :self.length], self.value[:, :, :self.length], self.valid[:, :self.length]
