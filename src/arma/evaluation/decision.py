"""``eval=decision``: the decision-following benchmark (paper §5.2, App. D). For every listed scene the target is
injected into the ego at the current frame, N futures are sampled with the other agents on the foundation, and
each sampled ego future is judged by the labeler (:mod:`arma.evaluation.judge`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from arma.evaluation.config import EvalConfig
from arma.evaluation.decision_list import read_list
from arma.evaluation.judge import Bounds, judge_scene
from arma.evaluation.rollouts import states_of
from arma.evaluation.scenes import EvalBatch, EvalItem, listed_items
from arma.evaluation.task import EvalTask
from arma.labels.meta_action import META_ACTION_NAMES
from arma.metrics.decision import DecisionFollowing


class DecisionTask(EvalTask):
    @classmethod
    def scenes(cls, cache: Path, ecfg: EvalConfig) -> list[EvalItem]:
        listed = [(c.scenario_id, c.target) for c in read_list(Path(str(ecfg.list)))]
        return listed_items(cache, listed, ecfg.limit_scenes, f"eval.list={ecfg.list}")

    def metric(self) -> DecisionFollowing:
        return DecisionFollowing()

    def evaluate(self, batch: EvalBatch, device: torch.device) -> list[dict[str, Any]]:
        ctx, cfg = self.ctx, self.ctx.cfg
        result = self.futures(batch, "sampled", [item.target for item in batch.items], device)
        bounds = Bounds(ctx.max_acc, ctx.max_yaw_rate, ctx.dt)
        records = []
        for b, (item, scene, sample) in enumerate(zip(batch.items, batch.scenes, batch.samples, strict=True)):
            verdict = judge_scene(scene, states_of(result, b), sample["agent_index"], sample["agent_sim"],
                                  item.target, cfg.num_steps, bounds, ctx.label_cfg)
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
