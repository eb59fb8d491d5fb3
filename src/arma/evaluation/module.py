"""The Lightning shell of an evaluation: ``trainer.test`` walks this process's share of the scenes (progress bar,
``trainer=ddp_cpu`` splits them), per-scene records are appended as they come, the task's metric states sync
across processes, and rank 0 writes metrics.json / metrics.csv / per_scene.csv and logs the scalars."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch.utils.data import DataLoader

from arma.evaluation.results import SceneLog, flat_rows, read_done, write_csv
from arma.evaluation.scenes import EvalBatch, EvalScenes, collate_eval
from arma.evaluation.task import EvalTask
from arma.utils.atomic import write_bytes_atomic

log = logging.getLogger(__name__)


class EvalModule(L.LightningModule):
    def __init__(self, task: EvalTask, out: Path, batch_size: int, resumed: list[dict[str, Any]]) -> None:
        super().__init__()
        self.task, self.out, self.batch_size = task, out, batch_size
        self.resumed = resumed
        self.scores = task.metric()
        done = {r["key"] for r in resumed}
        self.todo = [item for item in task.items if item.key not in done]
        self.scene_log: SceneLog | None = None
        self.summary: dict[str, Any] = {}
        self._t0 = 0.0
        self._scenes = 0

    def test_dataloader(self) -> DataLoader:
        scenes = EvalScenes(self.todo, self.global_rank, self.trainer.world_size)
        return DataLoader(scenes, batch_size=self.batch_size, shuffle=False, collate_fn=collate_eval)

    def transfer_batch_to_device(self, batch: EvalBatch, device: torch.device, dataloader_idx: int) -> EvalBatch:
        """Left as it is: the task moves what the networks read (scenes stay numpy)."""
        return batch

    def feed_resumed(self) -> None:
        """Feed the records of earlier runs to the metric (once, on rank 0: the sums then cover them)."""
        if self.global_rank == 0 and self.resumed:
            log.info("resuming: %d scenes already evaluated in %s", len(self.resumed), self.out)
            self.task.update(self.scores, self.resumed)

    def summarise(self, scenes: float, busy_seconds: float) -> dict[str, Any]:
        """metrics.json: the task's summary of the (synced) metric, the scenes of this run and earlier ones, and the
        process-seconds per scene of this run."""
        summary = self.task.summary(self.scores.compute())
        summary.update(eval_scenes_this_run=int(scenes), eval_scenes_resumed=len(self.resumed),
                       seconds_per_scene=busy_seconds / scenes if scenes else None)
        return summary

    def on_test_start(self) -> None:
        self.scene_log = SceneLog(self.out, self.global_rank)
        self.feed_resumed()
        self._t0 = time.perf_counter()

    def test_step(self, batch: EvalBatch, batch_idx: int) -> None:
        records = self.task.evaluate(batch, self.device)
        for item, record in zip(batch.items, records, strict=True):
            record["key"] = item.key
        assert self.scene_log is not None
        self.scene_log.write(records)
        self.task.update(self.scores, records)
        self._scenes += len(records)

    def on_test_epoch_end(self) -> None:
        seconds = time.perf_counter() - self._t0
        counts = torch.tensor([float(self._scenes), seconds], dtype=torch.float64)
        counts = self.trainer.strategy.reduce(counts, reduce_op="sum")
        self.summary = self.summarise(float(counts[0]), float(counts[1]))  # the metric syncs in compute()
        self.trainer.strategy.barrier()
        if self.global_rank == 0:
            self.write(self.summary)

    def write(self, summary: dict[str, Any]) -> None:
        """metrics.json, metrics.csv, per_scene.csv (all ranks' records), the loggers, the task's extra outputs."""
        records, torn = read_done(self.out)
        if torn:
            log.warning("%d torn per-scene lines (a killed write) were skipped", torn)
        write_bytes_atomic(self.out / "metrics.json", (json.dumps(summary, indent=1, sort_keys=True) + "\n").encode())
        scalars = {k: v for k, v in summary.items() if isinstance(v, int | float) and not isinstance(v, bool)}
        write_csv(self.out / "metrics.csv", [scalars])
        write_csv(self.out / "per_scene.csv", flat_rows(records))
        for logger in self.loggers:
            logger.log_metrics({f"eval/{k}": v for k, v in scalars.items()}, step=0)
            logger.save()
        self.task.finish(records)
