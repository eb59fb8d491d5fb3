"""What every stage shares: loss logging, torchmetrics per split, epoch timing, optimizer / scheduler, init, freezing.

A stage subclass builds its networks in :meth:`StageBase.build` and turns a batch into a :class:`StepOutput` in
:meth:`StageBase.compute`; everything else lives here.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from arma.models.config import ModelConfig, ModelConfigError, model_config
from arma.training.collate import TrainBatch
from arma.training.init_from import InitReport, check_hist_ma, freeze_modules, initialise_from
from arma.training.metrics import StageMetrics, StepOutput, topk_accuracy
from arma.training.state_check import check_state_shapes
from arma.utils.errors import UserError

EVAL_SPLITS = ("val", "test")


class StageBase(L.LightningModule):
    """A training stage. ``init`` = {ckpt, new}: weights to start from (not a resume); ``freeze``: submodules kept
    fixed and in eval mode (no dropout)."""

    kind: str = "arma"  # the model.kind this stage's networks need

    def __init__(self, model: Mapping[str, Any], optimizer: Callable[..., torch.optim.Optimizer],
                 scheduler: Callable[..., Any] | None = None, scheduler_interval: str = "step",
                 init: Mapping[str, Any] | None = None, freeze: Sequence[str] = (), name: str = "") -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["optimizer", "scheduler"])
        self.cfg: ModelConfig = model_config(dict(model))
        if self.cfg.kind != self.kind:
            raise ModelConfigError(f"model.kind={self.cfg.kind!r}: stage={name or type(self).__name__} needs "
                                   f"model.kind={self.kind!r} (model={self.kind})")
        if scheduler_interval not in ("step", "epoch"):
            raise UserError(f"stage.scheduler_interval={scheduler_interval!r}: must be 'step' or 'epoch'")
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        self.scheduler_interval = scheduler_interval
        self.init_cfg = dict(init or {})
        self.build()
        self.frozen = freeze_modules(self, list(freeze))
        self.train()  # the frozen submodules in eval mode from the start: Lightning's fit loop never calls train()
        self.metrics = nn.ModuleDict({split: StageMetrics(*self.metric_classes()) for split in EVAL_SPLITS})
        self.init_report: InitReport | None = None
        self.run_config: dict[str, Any] | None = None  # the resolved run config, for the loggers
        self._epoch_t0 = self._epoch_t1 = 0.0
        self._epoch_frames = 0

    # -- what a stage defines -------------------------------------------------------------------------------------

    def build(self) -> None:
        """Create the networks as attributes (their names are the checkpoint prefixes)."""
        raise NotImplementedError

    def compute(self, batch: TrainBatch) -> StepOutput:
        """Losses (``loss`` = total) and logits of one batch."""
        raise NotImplementedError

    def metric_classes(self) -> tuple[int | None, int | None]:
        """(d_a, d_c) of the token and meta-action metrics; None where the stage has no such logits."""
        return self.cfg.d_a, self.cfg.d_c

    # -- initialisation and freezing ------------------------------------------------------------------------------

    @property
    def init_checkpoint(self) -> str | None:
        """The checkpoint this run started from (recorded in metrics.json), if any."""
        return self.init_cfg.get("ckpt") or None

    def load_init(self) -> InitReport | None:
        """Load ``init.ckpt`` (strictly; tensors under ``init.new`` may be absent). A no-op without one."""
        if self.init_checkpoint:
            self.init_report = initialise_from(self, self.init_checkpoint, self.init_cfg.get("new", []),
                                               self.hparams["model"])
        return self.init_report

    def train(self, mode: bool = True) -> StageBase:
        """Train mode everywhere but the frozen submodules, which stay in eval mode."""
        super().train(mode)
        for module in self.frozen:
            module.eval()
        return self

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    # -- Lightning hooks ------------------------------------------------------------------------------------------

    def training_step(self, batch: TrainBatch, batch_idx: int) -> Tensor:
        out = self.compute(batch)
        self._log_losses(out, "train")
        self._epoch_frames += out.agent_frames
        return out.losses["loss"]

    def validation_step(self, batch: TrainBatch, batch_idx: int) -> Tensor:
        return self._eval_step(batch, "val")

    def test_step(self, batch: TrainBatch, batch_idx: int) -> Tensor:
        return self._eval_step(batch, "test")

    def _eval_step(self, batch: TrainBatch, split: str) -> Tensor:
        out = self.compute(batch)
        self._log_losses(out, split)
        metrics = self.metrics[split]
        metrics.update(out)
        for name, metric in metrics.scalar_metrics().items():
            self.log(f"{split}/{name}", metric, on_step=False, on_epoch=True)
        for name, (value, count) in self.eval_extras(batch, out).items():
            self.log(f"{split}/{name}", value, batch_size=count, sync_dist=True, on_step=False, on_epoch=True)
        return out.losses["loss"]

    def eval_extras(self, batch: TrainBatch, out: StepOutput) -> dict[str, tuple[Tensor, int]]:
        """Further validation / test means of a stage, as (value, weight) by log name (none here)."""
        return {}

    def _log_losses(self, out: StepOutput, split: str) -> None:
        """Loss terms (weighted by supervised agent-frames), batch accuracies on train, agent-frame counts."""
        n = max(out.agent_frames, 1)
        sync = split != "train"
        for name, value in {**out.losses, **out.extra}.items():
            self.log(f"{split}/{name}", value, prog_bar=name == "loss", batch_size=n, sync_dist=sync)
        if split == "train" and out.token_logits is not None:
            self.log("train/token_acc", topk_accuracy(out.token_logits.detach(), out.token_target, 1), batch_size=n)
        if split == "train" and out.meta_logits is not None:
            self.log("train/meta_acc", topk_accuracy(out.meta_logits.detach(), out.meta_target, 1), batch_size=n)
        self.log(f"{split}/agent_frames", float(out.agent_frames), reduce_fx="sum", batch_size=1, sync_dist=sync,
                 on_step=False, on_epoch=True)

    def setup(self, stage: str) -> None:
        """Give every logger the resolved run config (rank zero only; after the DDP processes start)."""
        if self.run_config is not None:
            for logger in self.loggers:
                logger.log_hyperparams({"config": self.run_config})

    def on_validation_epoch_end(self) -> None:
        self._log_per_class("val")

    def on_test_epoch_end(self) -> None:
        self._log_per_class("test")

    def _log_per_class(self, split: str) -> None:
        reduce = lambda x: self.trainer.strategy.reduce(x, reduce_op="sum")  # noqa: E731
        for name, value in self.metrics[split].per_class_f1(reduce).items():
            self.log(f"{split}/{name}", value)

    def on_train_epoch_start(self) -> None:
        self._epoch_t0 = self._epoch_t1 = time.perf_counter()
        self._epoch_frames = 0

    def on_train_batch_end(self, outputs: Any, batch: TrainBatch, batch_idx: int) -> None:
        self._epoch_t1 = time.perf_counter()  # the last one of the epoch ends the training part (validation after)

    def on_train_epoch_end(self) -> None:
        """Seconds of the epoch's training batches (slowest rank) and agent-frames per second (all ranks)."""
        seconds = self.trainer.strategy.reduce(torch.tensor(self._epoch_t1 - self._epoch_t0), reduce_op="max")
        frames = self.trainer.strategy.reduce(torch.tensor(float(self._epoch_frames)), reduce_op="sum")
        self.log("train/epoch_seconds", seconds, on_step=False, on_epoch=True)
        self.log("train/agent_frames_per_s", frames / seconds.clamp_min(1e-9), on_step=False, on_epoch=True)

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        check_hist_ma(self.hparams["model"], checkpoint, checkpoint["state_dict"], "ckpt_path")
        check_state_shapes(self.state_dict(), checkpoint["state_dict"], "ckpt_path")

    def _run_length(self, factory: Callable[..., Any]) -> dict[str, int]:
        """``total_steps`` for a schedule that takes it and was not given one: the run's optimizer steps."""
        param = inspect.signature(factory).parameters.get("total_steps")
        if param is None or param.default is not None:
            return {}
        return {"total_steps": int(self.trainer.estimated_stepping_batches)}

    def configure_optimizers(self) -> Any:
        optimizer = self.optimizer_factory(params=self.trainable_parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer=optimizer, **self._run_length(self.scheduler_factory))
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": self.scheduler_interval}}

