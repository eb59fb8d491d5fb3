"""What an evaluation kind defines: its scenes, how a batch becomes per-scene records, and the DDP-synced metric
those records feed (records are plain JSON, so a resumed run feeds the earlier ones back)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torchmetrics import Metric

from arma.evaluation.config import EvalConfig
from arma.evaluation.rollouts import Sampling, sample_futures
from arma.evaluation.scenes import EvalBatch, EvalItem, split_items
from arma.models.checkpoint import TrainedNetworks
from arma.rollout import RolloutResult, StepFn


@dataclass
class TaskContext:
    """What every task reads besides its batch."""

    cfg: EvalConfig
    nets: TrainedNetworks | None  # None: ckpt=log (the logged futures replayed)
    step_fn: StepFn | None
    label_cfg: Mapping[str, Any]
    seed: int
    max_acc: float
    max_yaw_rate: float
    dt: float
    out: Path  # the run directory


class EvalTask:
    """One evaluation kind (``eval=<name>``)."""

    def __init__(self, ctx: TaskContext, items: Sequence[EvalItem]) -> None:
        self.ctx, self.items = ctx, list(items)

    def sampling(self, ego: str) -> Sampling:
        cfg = self.ctx.cfg
        return Sampling(cfg.num_rollouts, cfg.num_steps, ego, cfg.others, cfg.inject_frames, cfg.sampling,
                        self.ctx.seed)

    def futures(self, batch: EvalBatch, ego: str, targets: Sequence[int] | None,
                device: torch.device) -> RolloutResult:
        """The batch's sampled futures (or the replayed log)."""
        return sample_futures(self.ctx.nets, self.ctx.step_fn, batch.batch, self.sampling(ego), targets, device)

    @classmethod
    def scenes(cls, cache: Path, ecfg: EvalConfig) -> list[EvalItem]:
        """The items to evaluate, from the split's cache: every scene (``eval.limit_scenes`` spread evenly)."""
        return split_items(cache, ecfg.limit_scenes)

    def metric(self) -> Metric:
        raise NotImplementedError

    def evaluate(self, batch: EvalBatch, device: torch.device) -> list[dict[str, Any]]:
        """Per-scene records of one batch (JSON-able; ``scenario_id`` in each)."""
        raise NotImplementedError

    def update(self, metric: Metric, records: Sequence[Mapping[str, Any]]) -> None:
        """Feed records to the metric."""
        raise NotImplementedError

    def summary(self, computed: Mapping[str, Any]) -> dict[str, Any]:
        """metrics.json content from the metric's (synced) compute()."""
        return {k: _plain(v) for k, v in computed.items()}

    def finish(self, out: Any, records: Sequence[Mapping[str, Any]]) -> None:
        """Extra outputs on rank 0 after all ranks finished (e.g. a submission)."""


def _plain(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.item() if value.numel() == 1 else value.tolist()
    return value
