"""``eval=decision``: the decision-following benchmark (paper §5.2, App. D). For every listed scene the target is
injected into the ego at the current frame, N futures are sampled with the other agents on the foundation, and
each sampled ego future is judged by the labeler (:mod:`arma.evaluation.judge`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from arma.evaluation.config import EvalConfig
from arma.evaluation.scenes import EvalBatch, EvalItem
from arma.evaluation.task import EvalTask, benchmark_items
from arma.labels.meta_action import META_ACTION_NAMES
from arma.metrics.decision import DecisionFollowing


class DecisionTask(EvalTask):
    @classmethod
    def scenes(cls, cache: Path, ecfg: EvalConfig) -> list[EvalItem]:
        return benchmark_items(cache, ecfg)

    def metric(self) -> DecisionFollowing:
        return DecisionFollowing()

    def evaluate(self, batch: EvalBatch, device: torch.device) -> list[dict[str, Any]]:
        result = self.futures(batch, "sampled", [item.target for item in batch.items], device)
        records = []
        for b, item in enumerate(batch.items):
            verdict = self.judge(result, batch, b)
            records.append({
                "scenario_id": item.scenario_id, "target": META_ACTION_NAMES[item.target],
                "samples": int(verdict.performed.shape[0]), "performed": int(verdict.performed.sum()),
                "reasonable": int(verdict.reasonable.sum()), "collision": int(verdict.collision.sum()),
                "offroad": int(verdict.offroad.sum()), "other_maneuver": int(verdict.other_maneuver.sum()),
                "infeasible": int((~verdict.feasible).sum()),
                "ego_labels": verdict.labels.tolist(),  # [R, S] the labeler's classes of each sampled future
                "ego_meta_actions": result.meta_actions[b, :, 0].tolist(),  # [R, S] c_t in force, -1 = none
            })
        return records

    def update(self, metric: DecisionFollowing, records: Sequence[Mapping[str, Any]]) -> None:
        if not records:
            return
        code = {name: i for i, name in enumerate(META_ACTION_NAMES)}
        column = lambda key: torch.tensor([r[key] for r in records])  # noqa: E731
        metric.update(torch.tensor([code[r["target"]] for r in records]), column("performed"),
                      column("reasonable"), column("samples"))
