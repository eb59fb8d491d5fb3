"""`stage=foundation`: next-control-token cross-entropy, teacher-forced over the whole window (paper §4.1)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import lightning as L
import torch
from torch import Tensor

from arma.models.foundation import FoundationModel
from arma.training.collate import TrainBatch
from arma.training.metrics import masked_cross_entropy, topk_accuracy
from arma.training.state_check import check_state_shapes


class FoundationStage(L.LightningModule):
    """CE(Â, A) over valid (agent, frame) pairs of the selected agents; inputs are the token-reconstructed states."""

    def __init__(self, model: Mapping[str, Any], optimizer: Callable[..., torch.optim.Optimizer]):
        super().__init__()
        self.save_hyperparameters(ignore=["optimizer"])
        self.model = FoundationModel(dict(model))
        self.optimizer_factory = optimizer

    def forward(self, batch: TrainBatch) -> Tensor:
        return self.model(batch.inputs)  # [B, N, T, d_a]

    def _step(self, batch: TrainBatch, split: str) -> Tensor:
        logits = self(batch)
        target = torch.where(batch.inputs.agent_mask[..., None], batch.tokens, -1)  # [B, N, T]
        loss, count = masked_cross_entropy(logits, target)
        n = int(count)
        sync = split != "train"
        self.log(f"{split}/loss", loss, prog_bar=True, batch_size=max(n, 1), sync_dist=sync)
        self.log(f"{split}/token_acc", topk_accuracy(logits, target, 1), batch_size=max(n, 1), sync_dist=sync)
        self.log(f"{split}/token_top5", topk_accuracy(logits, target, 5), batch_size=max(n, 1), sync_dist=sync)
        self.log(f"{split}/agent_frames", float(n), reduce_fx="sum", batch_size=1, sync_dist=sync, on_step=False,
                 on_epoch=True)
        return loss

    def training_step(self, batch: TrainBatch, batch_idx: int) -> Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: TrainBatch, batch_idx: int) -> Tensor:
        return self._step(batch, "val")

    def test_step(self, batch: TrainBatch, batch_idx: int) -> Tensor:
        return self._step(batch, "test")

    def transfer_batch_to_device(self, batch: TrainBatch, device: torch.device, dataloader_idx: int) -> TrainBatch:
        return batch.to(device)

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        check_state_shapes(self.state_dict(), checkpoint["state_dict"], "ckpt_path")

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return self.optimizer_factory(params=self.parameters())
