"""`model=regression stage=regression`: the UniAD-style one-shot regression baseline (paper §3, Eq. 3)."""

from __future__ import annotations

import torch

from arma.metrics.displacement import min_ade
from arma.models.regression import RegressionModel, RegressionOutput, future_targets
from arma.training.collate import TrainBatch
from arma.training.metrics import StepOutput
from arma.training.stages.base import StageBase


class RegressionStage(StageBase):
    """K trajectories per agent conditioned on the long-interval meta-action (teacher-forced), winner-take-all,
    plus mode and command classifiers; the command metrics are the meta-action metrics of this stage."""

    kind = "regression"

    def build(self) -> None:
        self.regression = RegressionModel(self.cfg)

    def metric_classes(self) -> tuple[int | None, int | None]:
        return None, self.cfg.d_c

    def compute(self, batch: TrainBatch) -> StepOutput:
        command = torch.where(batch.inputs.agent_mask, batch.long_label, -1)  # [B, N]
        out = self.regression(batch.inputs, command, batch.current_index)
        terms = self.regression.loss(out, batch.log_state, batch.log_valid, command, batch.inputs.agent_mask,
                                     batch.current_index)
        count = int(terms.pop("count"))
        losses = {"loss": terms["loss"], "traj_loss": terms["traj"], "mode_loss": terms["mode"],
                  "meta_loss": terms["command"]}
        return StepOutput(losses=losses, agent_frames=count * self.cfg.future_frames,
                          meta_logits=out.command_logits, meta_target=command, extra={"min_ade": _min_ade(out, batch)})


def _min_ade(out: RegressionOutput, batch: TrainBatch) -> torch.Tensor:
    """Mean over agents with a valid future of the best mode's mean displacement (m)."""
    target, valid = future_targets(batch.log_state, batch.log_valid, batch.current_index, out.traj.shape[3])
    modes = out.traj[..., :2].detach().movedim(2, 0).flatten(1, 2)  # [K, B*N, F, 2]
    ade = min_ade(modes, target[..., :2].flatten(0, 1), valid.flatten(0, 1))  # [B*N], NaN without a valid frame
    keep = ~ade.isnan() & (batch.inputs.agent_mask & batch.log_valid[:, :, batch.current_index]).flatten()
    return ade[keep].mean() if keep.any() else ade.new_zeros(())
