"""Losses and metrics of the stages: masked cross-entropy, and torchmetrics collections whose states sync under DDP."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch.nn.functional as F
from torch import Tensor, nn
from torchmetrics.classification import MulticlassAccuracy, MulticlassF1Score

from arma.labels.meta_action import META_ACTION_NAMES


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


@dataclass
class StepOutput:
    """What a stage computes on one batch: named loss terms (``loss`` is the total) and what the metrics read."""

    losses: dict[str, Tensor]
    agent_frames: int  # supervised (agent, frame) pairs of the batch (the throughput unit)
    token_logits: Tensor | None = None  # [..., d_a]
    token_target: Tensor | None = None  # [...] long, -1 ignore
    meta_logits: Tensor | None = None  # [..., d_c]
    meta_target: Tensor | None = None  # [...] long, -1 ignore
    extra: dict[str, Tensor] = field(default_factory=dict)  # further per-batch means to log (e.g. minADE)
    env: Tensor | None = None  # [B, N, T, D] T_env of the batch, where the stage decodes from one


def meta_class_names(d_c: int) -> list[str]:
    """Metric names of the d_c meta-action classes (``left_lane_change``, ...)."""
    return [META_ACTION_NAMES[c] if c < len(META_ACTION_NAMES) else f"class{c}" for c in range(d_c)]


class StageMetrics(nn.Module):
    """Token accuracy (top-1, top-5) and meta-action accuracy / per-class F1 over entries with target >= 0."""

    def __init__(self, d_a: int | None, d_c: int | None) -> None:
        super().__init__()
        self.token_acc = MulticlassAccuracy(d_a, top_k=1, average="micro") if d_a else None
        self.token_top5 = MulticlassAccuracy(d_a, top_k=min(5, d_a), average="micro") if d_a else None
        self.meta_acc = MulticlassAccuracy(d_c, average="micro") if d_c else None
        self.meta_f1 = MulticlassF1Score(d_c, average="none") if d_c else None
        self.class_names = meta_class_names(d_c) if d_c else []

    def update(self, out: StepOutput) -> None:
        """Accumulate one batch (only the kinds of logits the stage produced)."""
        if self.token_acc is not None and out.token_logits is not None:
            logits, target = _kept(out.token_logits, out.token_target)
            if target.numel():
                self.token_acc.update(logits, target)
                self.token_top5.update(logits, target)
        if self.meta_acc is not None and out.meta_logits is not None:
            logits, target = _kept(out.meta_logits, out.meta_target)
            if target.numel():
                self.meta_acc.update(logits, target)
                self.meta_f1.update(logits, target)

    def scalar_metrics(self) -> dict[str, MulticlassAccuracy]:
        """The scalar metric objects by log name suffix (Lightning computes, syncs and resets them)."""
        named = {"token_acc": self.token_acc, "token_top5": self.token_top5, "meta_acc": self.meta_acc}
        return {k: m for k, m in named.items() if m is not None and m.update_called}

    def per_class_f1(self, reduce_sum: Callable[[Tensor], Tensor]) -> dict[str, Tensor]:
        """Synced per-class F1 (``meta_f1/<class>``) and its macro mean over the classes present on any rank
        (``reduce_sum`` sums a tensor over ranks); resets the state."""
        if self.meta_f1 is None or not self.meta_f1.update_called:
            return {}
        state = self.meta_f1
        support = reduce_sum((state.tp + state.fn).float()) > 0  # [d_c]
        f1 = state.compute()  # [d_c]
        out = {f"meta_f1/{name}": f1[c] for c, name in enumerate(self.class_names) if support[c]}
        out["meta_f1_macro"] = f1[support].mean() if support.any() else f1.new_zeros(())
        state.reset()
        return out


def _kept(logits: Tensor, target: Tensor | None) -> tuple[Tensor, Tensor]:
    """Rows with target >= 0. logits [..., C], target [...] -> [M, C], [M]."""
    assert target is not None
    keep = target >= 0
    return logits[keep].detach(), target[keep]
