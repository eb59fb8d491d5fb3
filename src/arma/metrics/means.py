"""Per-scene fields averaged over scenes, as DDP-synced sums (the official sim-agents aggregation is this plain
mean over scenarios)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor
from torchmetrics import Metric


class FieldMeans(Metric):
    """``update(values [S, F])`` with one column per name; ``compute()`` -> {name: mean over scenes}."""

    full_state_update = False

    def __init__(self, names: Sequence[str], **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.names = tuple(names)
        self.add_state("total", default=torch.zeros(len(self.names), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, values: Tensor) -> None:
        if values.ndim != 2 or values.shape[1] != len(self.names):
            raise ValueError(f"FieldMeans.update: values of shape {tuple(values.shape)}, "
                             f"expected [S, {len(self.names)}]")
        self.total += values.to(self.total).sum(dim=0)
        self.count += values.shape[0]

    def compute(self) -> dict[str, Tensor]:
        mean = self.total / self.count.clamp_min(1)
        return {name: mean[i] for i, name in enumerate(self.names)}
