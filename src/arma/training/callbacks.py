"""Run-level callbacks: the ``metrics.json`` summary of every run."""

from __future__ import annotations

import hashlib
import json
import os
import random
import time
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint

from arma.utils.atomic import write_json_atomic


def _scalars(metrics: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in sorted(metrics.items()) if getattr(v, "numel", lambda: 1)() == 1}


class MetricsJson(Callback):
    """Writes the last logged metrics, the step, the epoch and the best checkpoint to ``path``.

    Rank 0 writes ``path``; with several processes every rank also writes ``<stem>.rank<r>.json`` so runs can
    check that ranks agree.
    """

    def __init__(self, path: str):
        self.path = Path(path)
        self.sections: dict[str, dict[str, float]] = {}
        self.train_seconds = 0.0
        self._t0 = 0.0

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._t0 = time.perf_counter()

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.train_seconds = time.perf_counter() - self._t0

    def _write(self, trainer: L.Trainer, pl_module: L.LightningModule, section: str) -> None:
        self.sections[section] = _scalars(trainer.callback_metrics)
        ckpt = next((c for c in trainer.callbacks if isinstance(c, ModelCheckpoint) and c.monitor), None)
        clock = next((c for c in trainer.callbacks if isinstance(c, ElapsedTime)), None)
        summary = {
            **self.sections, "global_step": trainer.global_step, "epoch": trainer.current_epoch,
            "world_size": trainer.world_size, "train_seconds": round(self.train_seconds, 3),
            "fit_seconds_all_sessions": round(clock.total_seconds, 3) if clock else None,
            "best_checkpoint": ckpt.best_model_path if ckpt else None,
            "best_score": float(ckpt.best_model_score) if ckpt and ckpt.best_model_score is not None else None,
            "stage": pl_module.hparams.get("name"), "init_checkpoint": getattr(pl_module, "init_checkpoint", None),
            "weights_sha256": weights_digest(pl_module),
        }
        if trainer.world_size > 1:
            write_json_atomic(self.path.with_name(f"{self.path.stem}.rank{trainer.global_rank}.json"), summary)
        if trainer.is_global_zero:
            write_json_atomic(self.path, summary)

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._write(trainer, pl_module, "fit")

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._write(trainer, pl_module, "test")


class ElapsedTime(Callback):
    """Logs ``time/elapsed_s`` (wall seconds of fitting, over every session of a resumed run: the checkpoint
    carries the seconds of the earlier ones) at every validation, for learning curves over time."""

    def __init__(self) -> None:
        self._t0 = 0.0
        self.earlier = 0.0  # seconds of the sessions before this one (from the checkpoint resumed)

    @property
    def total_seconds(self) -> float:
        return self.earlier + (time.perf_counter() - self._t0 if self._t0 else 0.0)

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._t0 = time.perf_counter()

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.state.fn == "fit":
            pl_module.log("time/elapsed_s", self.total_seconds)

    def state_dict(self) -> dict[str, Any]:
        return {"elapsed_s": self.total_seconds}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.earlier = float(state_dict.get("elapsed_s", 0.0))


class RngState(Callback):
    """Saves the Python, numpy and torch random states in checkpoints and restores them on resume, so dropout
    and sampling continue exactly where an interrupted run stopped."""

    def state_dict(self) -> dict[str, Any]:
        name, keys, pos, has_gauss, gauss = np.random.get_state()
        numpy_state = (name, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, gauss)
        return {"python": random.getstate(), "numpy": numpy_state, "torch": torch.get_rng_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        random.setstate(state_dict["python"])
        name, keys, pos, has_gauss, gauss = state_dict["numpy"]
        np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
        torch.set_rng_state(state_dict["torch"])


class StepCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` every N training steps that leaves a batch followed by a validation to the checkpoint
    written after it (``callbacks.model_checkpoint``, ``save_last``).

    Lightning resumes a checkpoint written at a batch's end past that batch, validation included: a run killed
    during the validation that follows would resume without it, and its row and best checkpoint never come.
    ``ModelCheckpoint`` writes last.ckpt after a validation only when the validation saved a best checkpoint, so
    a deferred batch gets its last.ckpt here once the validation has ended: otherwise a run whose last validation
    does not improve would end with a last.ckpt up to N steps short of its final weights.
    """

    _deferred_step: int | None = None

    @property
    def state_key(self) -> str:
        """``ModelCheckpoint``'s own key, so a run checkpointed by a plain ``ModelCheckpoint`` resumes its state."""
        return "ModelCheckpoint" + super().state_key.removeprefix(type(self).__qualname__)

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        epoch_loop = trainer.fit_loop.epoch_loop
        if epoch_loop._should_check_val_fx(trainer.fit_loop._data_fetcher):  # the very test Lightning runs next
            self._deferred_step = trainer.global_step
            return
        super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_validation_end(trainer, pl_module)
        deferred, self._deferred_step = self._deferred_step, None
        if deferred == trainer.global_step and not self._should_skip_saving_checkpoint(trainer):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))


class StepLogRow(Callback):
    """Carries a training batch's logged row in a checkpoint saved at the end of that batch.

    Lightning writes a batch's row to the loggers only after every batch-end callback has run, the step
    checkpoint among them: a run killed in between would resume from that checkpoint without the row, and never
    log it again. The row travels in the checkpoint (:data:`KEY`); on resume the CSV logger writes it back where
    its file lacks it (:meth:`arma.training.loggers.CSVLogger.keep_until`).
    """

    KEY = "arma_step_log_row"

    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict[str, Any]) -> None:
        connector = trainer._logger_connector  # Lightning's own record of what this batch logs
        if not trainer.training or connector._first_loop_iter is None or not connector.should_update_logs:
            return
        if trainer.fit_loop._should_accumulate():
            return
        row = {k: float(v) for k, v in connector.metrics["log"].items()}
        if row:
            checkpoint[self.KEY] = {"epoch": trainer.current_epoch, **row,
                                    "step": trainer.fit_loop.epoch_loop._batches_that_stepped}


class CpuThreads(Callback):
    """On CPU, gives each of the node's processes an equal share of the cores for intra-op threads (several
    DDP processes each using every core oversubscribe them)."""

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if trainer.strategy.root_device.type == "cpu" and trainer.num_devices > 1:
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // trainer.num_devices))


def weights_digest(module: torch.nn.Module) -> str:
    """SHA-256 of every state tensor's bytes in order: equal digests = bit-identical weights (e.g. across ranks)."""
    digest = hashlib.sha256()
    for name, tensor in module.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().view(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def read_metrics(path: str | Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())
