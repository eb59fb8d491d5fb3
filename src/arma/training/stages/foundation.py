"""`stage=foundation`: next-control-token cross-entropy, teacher-forced over the whole window (paper §4.1)."""

from __future__ import annotations

import torch
from torch import Tensor

from arma.models.foundation import FoundationModel
from arma.training.collate import TrainBatch
from arma.training.metrics import StepOutput, masked_cross_entropy
from arma.training.stages.base import StageBase


def token_target(batch: TrainBatch) -> Tensor:
    """[B, N, T] control tokens of real agents (-1 ignore)."""
    return torch.where(batch.inputs.agent_mask[..., None], batch.tokens, -1)


class FoundationStage(StageBase):
    """CE(Â, A) over valid (agent, frame) pairs of the selected agents; inputs are the token-reconstructed states."""

    def build(self) -> None:
        self.foundation = FoundationModel(self.cfg)

    def metric_classes(self) -> tuple[int | None, int | None]:
        return self.cfg.d_a, None

    def compute(self, batch: TrainBatch) -> StepOutput:
        logits = self.foundation(batch.inputs)  # [B, N, T, d_a]
        target = token_target(batch)
        loss, count = masked_cross_entropy(logits, target)
        return StepOutput(losses={"loss": loss, "action_loss": loss}, agent_frames=int(count), token_logits=logits,
                          token_target=target)
