"""``eval=realism`` (paper §5.3, Table 3): the Waymo Sim Agents metrics of 32 closed-loop rollouts per scene,
for the foundation alone or a controllable model with sampled meta-actions (same scenes, same seeds);
``eval.export=true`` also writes the rollouts as a sim-agents submission."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from arma.data.womd.submission import Rollouts, SubmissionMetadata, package_submission, write_submission
from arma.evaluation.poses import submission_poses
from arma.evaluation.rollouts import states_of
from arma.evaluation.scenes import EvalBatch, EvalItem
from arma.evaluation.task import EvalTask, TaskContext
from arma.metrics.means import FieldMeans
from arma.metrics.realism import buckets, score_scenario
from arma.metrics.realism.score import SCENARIO_FIELDS
from arma.utils.atomic import write_npz_atomic
from arma.utils.errors import UserError

ROLLOUTS_DIR = "rollouts"
SUBMISSION_DIR = "submission"


def submission_metadata(values: Mapping[str, Any], nets_parameters: int) -> SubmissionMetadata:
    """The submission's method description from ``eval.submission`` (``num_model_parameters`` defaults to the
    checkpoint's count); a missing or wrong field fails naming ``eval.submission.<field>``."""
    values = dict(values)
    values.setdefault("num_model_parameters", _parameters_text(nets_parameters))
    values["authors"] = tuple(values.get("authors") or ())
    values["public_model_names"] = tuple(values.get("public_model_names") or ())
    try:
        return SubmissionMetadata(**values).check()
    except TypeError as err:
        raise UserError(f"eval.submission: {err}") from None
    except ValueError as err:
        raise UserError(f"eval.submission: {err} (set eval.submission.<field>)") from None


def _parameters_text(count: int) -> str:
    for suffix, scale in (("B", 1e9), ("M", 1e6), ("K", 1e3)):
        if count >= scale:
            return f"{count / scale:.1f}{suffix}"
    return str(count)


class RealismTask(EvalTask):
    def __init__(self, ctx: TaskContext, items: Sequence[EvalItem]) -> None:
        super().__init__(ctx, items)
        self.metadata = None
        if ctx.cfg.export:
            nets = ctx.nets
            modules = () if nets is None else (nets.foundation, nets.predictor, nets.injector, nets.regression)
            count = sum(p.numel() for m in modules if m is not None for p in m.parameters())
            self.metadata = submission_metadata(ctx.cfg.submission, count)

    def metric(self) -> FieldMeans:
        return FieldMeans(SCENARIO_FIELDS)

    def evaluate(self, batch: EvalBatch, device: torch.device) -> list[dict[str, Any]]:
        cfg = self.ctx.cfg
        result = self.futures(batch, cfg.ego, None, device)
        records = []
        for b, (item, scene, sample) in enumerate(zip(batch.items, batch.scenes, batch.samples, strict=True)):
            n = sample["agent_index"].shape[0]
            poses = submission_poses(scene, states_of(result, b)[:, :n], sample["agent_index"], sample["agent_sim"],
                                     cfg.num_steps)
            scores = score_scenario(scene, poses.object_id, poses.x, poses.y, poses.z, poses.heading, cfg.config,
                                    official_quirks=cfg.official_quirks)
            if self.metadata is not None:
                write_npz_atomic(self._rollouts_file(scene.scenario_id), {
                    "object_id": poses.object_id, "x": poses.x, "y": poses.y, "z": poses.z,
                    "heading": poses.heading})
            records.append({"scenario_id": item.scenario_id, "objects": int(poses.object_id.shape[0]),
                            "extrapolated": int(poses.extrapolated.sum()), **scores})
        return records

    def _rollouts_file(self, scenario_id: str) -> Path:
        return self.ctx.out / ROLLOUTS_DIR / f"{scenario_id}.npz"

    def update(self, metric: FieldMeans, records: Sequence[Mapping[str, Any]]) -> None:
        if records:
            metric.update(torch.tensor([[float(r[k]) for k in SCENARIO_FIELDS] for r in records], dtype=torch.float64))

    def summary(self, computed: Mapping[str, Any]) -> dict[str, Any]:
        means = {k: float(v) for k, v in computed.items()}
        out = {**means, **buckets(means, self.ctx.cfg.config)}
        out["config"] = self.ctx.cfg.config
        return out

    def finish(self, records: Sequence[Mapping[str, Any]]) -> None:
        """Write the submission shards and the .tar.gz from the per-scene rollout files."""
        if self.metadata is None:
            return
        rollouts = []
        for r in sorted(records, key=lambda r: r["scenario_id"]):
            with np.load(self._rollouts_file(r["scenario_id"])) as z:
                rollouts.append(Rollouts(r["scenario_id"], z["object_id"], z["x"], z["y"], z["z"], z["heading"]))
        folder = self.ctx.out / SUBMISSION_DIR
        shards = write_submission(folder / "arma", rollouts, self.metadata)
        package_submission(shards, folder / "submission.tar.gz")
