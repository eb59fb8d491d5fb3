"""``eval=decision``: the decision-following benchmark (paper §5.2, App. D). For every listed scene the target is
injected into the ego at the current frame, N futures are sampled with the other agents on the foundation, and
each sampled ego future is judged by the labeler (:mod:`arma.evaluation.judge`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from arma.evaluation.config import EvalConfig
from arma.evaluation.generate import ego_verdicts
from arma.evaluation.judge import Judgement
from arma.evaluation.rollouts import forced_frames, states_of
from arma.evaluation.scenes import EvalBatch, EvalItem
from arma.evaluation.task import EvalTask, benchmark_items
from arma.labels.meta_action import META_ACTION_NAMES
from arma.metrics.decision import DecisionFollowing
from arma.rollout import RolloutResult
from arma.viz.viewer import RolloutSet, write_viewer

VIEWER_DIR = "viewers"  # eval.viewer_scenes: <run>/viewers/<scenario id>.html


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
            if item.scenario_id in self.ctx.cfg.viewer_scenes:
                self.write_viewer(result, batch, b, verdict)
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

    def write_viewer(self, result: RolloutResult, batch: EvalBatch, b: int, verdict: Judgement) -> Path:
        """The HTML viewer of scene ``b``'s samples: the target injected into the ego, the judge's verdicts."""
        item, agents = batch.items[b], batch.samples[b]["agent_index"]
        n, steps = agents.shape[0], self.ctx.cfg.num_steps
        states = states_of(result, b)[:, :n]                       # [R, n, T, 4]
        current = states.shape[2] - 1 - steps
        injected = np.zeros((n, steps), bool)
        injected[0, :forced_frames(self.ctx.nets, self.ctx.cfg.inject_frames, steps)] = True  # the ego: first agent
        sampled = RolloutSet.from_steps(
            f"{META_ACTION_NAMES[item.target]} injected", states, result.valid[b, :, :n].cpu().numpy(),
            result.meta_actions[b, :, :n].cpu().numpy(), injected, current,
            ego_verdicts(verdict, item.target, current + 1))
        out = self.ctx.out / VIEWER_DIR / f"{item.scenario_id}.html"
        return write_viewer(batch.scenes[b], agents, [sampled], out,
                            f"{item.scenario_id}: {META_ACTION_NAMES[item.target]} (decision benchmark)")

    def update(self, metric: DecisionFollowing, records: Sequence[Mapping[str, Any]]) -> None:
        if not records:
            return
        code = {name: i for i, name in enumerate(META_ACTION_NAMES)}
        column = lambda key: torch.tensor([r[key] for r in records])  # noqa: E731
        metric.update(torch.tensor([code[r["target"]] for r in records]), column("performed"),
                      column("reasonable"), column("samples"))
