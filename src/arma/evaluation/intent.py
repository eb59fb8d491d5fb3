"""``eval=intent`` (paper App. E.1): teacher-forced meta-action prediction on a split (accuracy, per-class F1,
confusion matrix), and on the benchmark's lane-change and turn scenes the rate at which rollouts return to keep
lane once the injected maneuver is done (frame-level models only: an interval model holds its meta-action)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from arma.evaluation.config import EvalConfig
from arma.evaluation.scenes import EvalBatch, EvalItem, select, split_items
from arma.evaluation.task import EvalTask, TaskContext, benchmark_items
from arma.labels.meta_action import MetaAction
from arma.metrics.intent import IntentMetric, confusion, maneuver_end, returns_to_keep_lane
from arma.models.checkpoint import TrainedNetworks
from arma.training.collate import TrainBatch
from arma.utils.errors import UserError

TEACHER, RETURN = "teacher_forced", "return"
RETURN_CLASSES = (MetaAction.LEFT_LANE_CHANGE, MetaAction.RIGHT_LANE_CHANGE, MetaAction.TURN_LEFT,
                  MetaAction.TURN_RIGHT)


@torch.no_grad()
def teacher_forced_meta(nets: TrainedNetworks, batch: TrainBatch) -> tuple[Tensor, Tensor]:
    """Predicted meta-action and target of every labelled entry: per frame for frame-level models ([B, N, T], the
    predictor reading the logged C_<t), per agent for interval models and the regression baseline ([B, N], the
    long-interval label from the history alone)."""
    inputs, now = batch.inputs, batch.current_index + 1
    interval_target = torch.where(inputs.agent_mask & inputs.agent_valid[:, :, batch.current_index],
                                  batch.long_label, -1)
    if nets.regression is not None:
        none = torch.full_like(interval_target, -1)  # the command classifier reads the history alone
        return nets.regression(inputs, none, batch.current_index).command_logits.argmax(-1), interval_target
    assert nets.predictor is not None and nets.foundation is not None
    keys = inputs.agent_keys()
    env = nets.foundation.encode_env(inputs)
    if nets.meta_horizon == "interval":
        return nets.predictor(env[:, :, :now], None, keys[:, :, :now])[:, :, -1].argmax(-1), interval_target
    target = torch.where(inputs.agent_mask[..., None], batch.meta_action, -1)
    return nets.predictor(env, target, keys).argmax(-1), target


class IntentTask(EvalTask):
    def __init__(self, ctx: TaskContext, items: Sequence[EvalItem]) -> None:
        nets = ctx.nets
        if nets is None:
            raise UserError("eval=intent: ckpt=log replays the logged futures, which predict no meta-actions (use a "
                            "meta / joint / long_interval / regression checkpoint)")
        if nets.regression is None and nets.predictor is None:
            raise UserError(f"eval=intent: ckpt={nets.path} is a {nets.stage} checkpoint, which predicts no "
                            "meta-actions (use a meta / joint / long_interval / regression checkpoint)")
        super().__init__(ctx, items)

    @classmethod
    def scenes(cls, cache: Path, ecfg: EvalConfig) -> list[EvalItem]:
        return split_items(cache, ecfg.limit_scenes, TEACHER) + benchmark_items(cache, ecfg, RETURN_CLASSES, RETURN)

    def metric(self) -> IntentMetric:
        return IntentMetric()

    def evaluate(self, batch: EvalBatch, device: torch.device) -> list[dict[str, Any]]:
        records: dict[str, dict[str, Any]] = {}
        teacher = select(batch, TEACHER)
        if teacher is not None:
            records.update(self._teacher_forced(teacher, device))
        returning = select(batch, RETURN)
        if returning is not None:
            records.update(self._returns(returning, device))
        return [records[item.key] for item in batch.items]

    def _teacher_forced(self, batch: EvalBatch, device: torch.device) -> dict[str, dict[str, Any]]:
        assert self.ctx.nets is not None
        predicted, target = teacher_forced_meta(self.ctx.nets, batch.batch.to(device))
        out = {}
        for b, item in enumerate(batch.items):
            cm = confusion(predicted[b].cpu().numpy(), target[b].cpu().numpy())
            out[item.key] = {"scenario_id": item.scenario_id, "part": TEACHER, "frames": int(cm.sum()),
                             "correct": int(np.trace(cm)), "confusion": cm.tolist()}
        return out

    def _returns(self, batch: EvalBatch, device: torch.device) -> dict[str, dict[str, Any]]:
        ctx, cfg = self.ctx, self.ctx.cfg
        assert ctx.nets is not None
        frame_level = ctx.nets.meta_horizon == "frame"
        out = {}
        if frame_level:
            result = self.futures(batch, "sampled", [i.target for i in batch.items], device)
        for b, item in enumerate(batch.items):
            record: dict[str, Any] = {"scenario_id": item.scenario_id, "part": RETURN, "finished": 0, "returned": 0}
            if frame_level:
                end = maneuver_end(self.judge(result, batch, b).labels, item.target)
                back = returns_to_keep_lane(result.meta_actions[b, :, 0].cpu().numpy(), end, cfg.return_window)
                record.update(finished=int((end >= 0).sum()), returned=int(back.sum()))
            out[item.key] = record
        return out

    def update(self, metric: IntentMetric, records: Sequence[Mapping[str, Any]]) -> None:
        for r in records:
            if r["part"] == TEACHER:
                metric.update(confusion=torch.tensor(r["confusion"], dtype=torch.float64))
            else:
                metric.update(finished=int(r["finished"]), returned=int(r["returned"]))

    def summary(self, computed: Mapping[str, Any]) -> dict[str, Any]:
        out = super().summary(computed)
        if self.ctx.nets is None or self.ctx.nets.meta_horizon != "frame":
            out["return_rate"] = None  # an interval model holds its meta-action: it cannot return
        return out
