"""What an evaluation kind defines: its scenes, how a batch becomes per-scene records, and the DDP-synced metric
those records feed (records are plain JSON, so a resumed run feeds the earlier ones back)."""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torchmetrics import Metric

from arma.evaluation.config import EvalConfig
from arma.evaluation.decision_list import read_list
from arma.evaluation.judge import Bounds, Judgement, judge_scene
from arma.evaluation.rollouts import LOG_REPLAY, Sampling, sample_futures, states_of
from arma.evaluation.scenes import EvalBatch, EvalItem, listed_items, split_items
from arma.models.checkpoint import TrainedNetworks
from arma.rollout import RolloutResult, StepFn


@dataclass
class TaskContext:
    """What every task reads besides its batch."""

    cfg: EvalConfig
    nets: TrainedNetworks | None  # None: a replay (ckpt=log / momentum / constant_velocity)
    step_fn: StepFn | None
    label_cfg: Mapping[str, Any]
    seed: int
    bounds: Bounds  # the token grid's kinematic range, for the judge
    out: Path  # the run directory
    replay: str = LOG_REPLAY  # what replaces the rollouts when nets is None (rollouts.REPLAYS)


class EvalTask:
    """One evaluation kind (``eval=<name>``)."""

    def __init__(self, ctx: TaskContext, items: Sequence[EvalItem]) -> None:
        self.ctx, self.items = ctx, list(items)

    def sampling(self, ego: str) -> Sampling:
        cfg = self.ctx.cfg
        inject = cfg.num_steps if cfg.protocol == "hold" else cfg.inject_frames
        return Sampling(cfg.num_rollouts, cfg.num_steps, ego, cfg.others, inject, cfg.sampling, self.ctx.seed)

    def futures(self, batch: EvalBatch, ego: str, targets: Sequence[int] | None,
                device: torch.device) -> RolloutResult:
        """The batch's sampled futures (or the replayed log)."""
        return sample_futures(self.ctx.nets, self.ctx.step_fn, batch.batch, self.sampling(ego), targets, device,
                              self.ctx.replay, self.ctx.bounds.dt)

    def judge(self, result: RolloutResult, batch: EvalBatch, b: int) -> Judgement:
        """The labeler's verdict on the ego's samples of scene ``b`` against its item's target."""
        sample = batch.samples[b]
        return judge_scene(batch.scenes[b], states_of(result, b), sample["agent_index"], sample["agent_sim"],
                           batch.items[b].target, self.ctx.cfg.num_steps, self.ctx.bounds, self.ctx.label_cfg)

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

    def finish(self, records: Sequence[Mapping[str, Any]]) -> None:
        """Extra outputs on rank 0 after all ranks finished (e.g. a submission)."""


def benchmark_items(cache: Path, ecfg: EvalConfig, classes: Collection[int] | None = None,
                    part: str = "") -> list[EvalItem]:
    """The scenes of the benchmark list ``eval.list`` (those of ``classes`` only, when given), as items of ``part``."""
    listed = [(c.scenario_id, c.target) for c in read_list(Path(str(ecfg.list)))
              if classes is None or c.target in classes]
    return listed_items(cache, listed, ecfg.limit_scenes, f"eval.list={ecfg.list}", part)


def _plain(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.item() if value.numel() == 1 else value.tolist()
    return value
