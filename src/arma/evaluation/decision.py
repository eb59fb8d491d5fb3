"""``eval=decision``: the decision-following benchmark (paper §5.2, App. D). For every listed scene the target is
injected into the ego at the current frame (``eval.protocol=paper``: for ``eval.inject_frames`` frames, then the
model's own meta-actions; ``hold``: over the whole horizon), N futures are sampled with the other agents on the
foundation, and each sampled ego future is judged by the labeler (:mod:`arma.evaluation.judge`).

Control measurements on the same scenes and seeds: with ``eval.no_injection`` the same model also samples every
scene with no injection (its own meta-actions), which gives the injection gain; with ``eval.inject_counterfactuals`` the
list's counterfactual targets (maneuvers the log does not do, where the map allows them) are injected too, each an
item of part ``counterfactual/<class>``. A model without a meta-action input (a foundation, the replays) is its own
no-injection row: its samples do not depend on the target."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from arma.evaluation.config import EvalConfig
from arma.evaluation.decision_list import read_list
from arma.evaluation.generate import ego_verdicts
from arma.evaluation.judge import Judgement
from arma.evaluation.rollouts import forced_frames, states_of
from arma.evaluation.scenes import EvalBatch, EvalItem
from arma.evaluation.task import EvalTask, TaskContext, benchmark_items
from arma.labels.meta_action import META_ACTION_NAMES
from arma.metrics.decision import CAUSES, DecisionFollowing, held_frames, performs
from arma.rollout import RolloutResult
from arma.viz.viewer import RolloutSet, write_viewer

VIEWER_DIR = "viewers"  # eval.viewer_scenes: <run>/viewers/<scenario id>.html


COUNTERFACTUAL = "counterfactual"  # item part prefix: counterfactual/<class>


CACHED_BATCHES = 8  # rollouts kept per batch of scenes, for the items of the same scenes that follow


def with_counterfactuals(ecfg: EvalConfig, logged: Sequence[EvalItem]) -> list[EvalItem]:
    """``logged``, each scene's item followed by one item per counterfactual target the list gives it (so the items
    of one scene are neighbours and share its no-injection rollout)."""
    counterfactuals = {c.scenario_id: c.counterfactuals for c in read_list(Path(str(ecfg.list)))}
    return [x for item in logged for x in (item, *(
        EvalItem(item.sample_path, item.scenario_id, cf.target, f"{COUNTERFACTUAL}/{META_ACTION_NAMES[cf.target]}")
        for cf in counterfactuals.get(item.scenario_id, ())))]


def _remember(cache: dict[tuple[str, ...], Any], key: tuple[str, ...], value: Any) -> None:
    """Keep ``value`` under ``key``, dropping the oldest entries beyond :data:`CACHED_BATCHES`."""
    cache[key] = value
    while len(cache) > CACHED_BATCHES:
        cache.pop(next(iter(cache)))


class DecisionTask(EvalTask):
    def __init__(self, ctx: TaskContext, items: Sequence[EvalItem]) -> None:
        super().__init__(ctx, items)
        self._free: dict[tuple[str, ...], list[np.ndarray]] = {}  # batch's scenario ids -> per scene labels [R, S]
        self._plain: dict[tuple[str, ...], RolloutResult] = {}  # the same, rollouts of a model without control input

    @classmethod
    def scenes(cls, cache: Path, ecfg: EvalConfig) -> list[EvalItem]:
        logged = benchmark_items(cache, ecfg)
        return with_counterfactuals(ecfg, logged) if ecfg.inject_counterfactuals else logged

    def metric(self) -> DecisionFollowing:
        return DecisionFollowing()

    def takes_injection(self) -> bool:
        """Whether the model's samples depend on an injected target (a meta-action input)."""
        nets = self.ctx.nets
        return nets is not None and forced_frames(nets, self.ctx.cfg.inject_frames, self.ctx.cfg.num_steps) > 0

    def free_labels(self, batch: EvalBatch, device: torch.device) -> list[np.ndarray] | None:
        """Per scene of the batch, the labeler's classes [R, S] of its samples with no injection (None when not
        measured). The same scenes draw the same seeds, so the samples are those of the injected run but for the
        injection; they are kept per batch of scenes and shared by its counterfactual items."""
        if not (self.ctx.cfg.no_injection and self.takes_injection()):
            return None
        key = tuple(item.scenario_id for item in batch.items)
        if key not in self._free:
            free = self.futures(batch, "sampled", None, device)
            _remember(self._free, key, [self.judge(free, batch, b).labels for b in range(len(batch.items))])
        return self._free[key]

    def injected_futures(self, batch: EvalBatch, device: torch.device) -> RolloutResult:
        """The batch's samples with each item's target injected; a model without control input draws the same
        samples whatever the target, so its rollouts are kept per batch of scenes."""
        if self.takes_injection():
            return self.futures(batch, "sampled", [item.target for item in batch.items], device)
        key = tuple(item.scenario_id for item in batch.items)
        if key not in self._plain:
            _remember(self._plain, key, self.futures(batch, "sampled", None, device))
        return self._plain[key]

    def evaluate(self, batch: EvalBatch, device: torch.device) -> list[dict[str, Any]]:
        result = self.injected_futures(batch, device)
        free = self.free_labels(batch, device)
        controllable = self.takes_injection()
        records = []
        for b, item in enumerate(batch.items):
            verdict = self.judge(result, batch, b)
            free_performed = int(verdict.performed.sum())  # no control input: its own no-injection row
            if free is not None:
                free_performed = int(performs(free[b], item.target).sum())
            elif controllable:
                free_performed = -1  # not measured (eval.no_injection=false)
            meta = result.meta_actions[b, :, 0].cpu().numpy()  # [R, S] the ego's c_t in force, -1 = none
            held = int(held_frames(meta, item.target).sum()) if controllable else -1
            if item.scenario_id in self.ctx.cfg.viewer_scenes and not item.part:
                self.write_viewer(result, batch, b, verdict)
            records.append({
                "scenario_id": item.scenario_id, "target": META_ACTION_NAMES[item.target], "part": item.part,
                "samples": int(verdict.performed.shape[0]), "performed": int(verdict.performed.sum()),
                "reasonable": int(verdict.reasonable.sum()), "collision": int(verdict.collision.sum()),
                "offroad": int(verdict.offroad.sum()), "other_maneuver": int(verdict.other_maneuver.sum()),
                "infeasible": int((~verdict.feasible).sum()), "free_performed": free_performed, "held": held,
                "ego_labels": verdict.labels.tolist(),  # [R, S] the labeler's classes of each sampled future
                "ego_meta_actions": meta.tolist(),
            })
        return records

    def write_viewer(self, result: RolloutResult, batch: EvalBatch, b: int, verdict: Judgement) -> Path:
        """The HTML viewer of scene ``b``'s samples: the target injected into the ego, the judge's verdicts."""
        item, agents = batch.items[b], batch.samples[b]["agent_index"]
        n, steps = agents.shape[0], self.ctx.cfg.num_steps
        states = states_of(result, b)[:, :n]                       # [R, n, T, 4]
        current = states.shape[2] - 1 - steps
        injected = np.zeros((n, steps), bool)
        forced = forced_frames(self.ctx.nets, self.sampling("sampled").inject_frames, steps)
        injected[0, :forced] = True  # the ego: first agent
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
        causes = torch.stack([column(cause) for cause in CAUSES], dim=1)  # [S, 4]
        free = torch.tensor([r.get("free_performed", -1) for r in records])
        counterfactual = torch.tensor([str(r.get("part", "")).startswith(COUNTERFACTUAL) for r in records])
        held = torch.tensor([r.get("held", -1) for r in records])
        metric.update(torch.tensor([code[r["target"]] for r in records]), column("performed"),
                      column("reasonable"), column("samples"), causes, free, counterfactual, held)
