"""LightningDataModule over the preprocessing caches of a prepared dataset."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning as L
import torch
from omegaconf import DictConfig
from torch.utils.data import DataLoader

from arma.data.prepare import planned_shards
from arma.preprocess.cache import prepared_cache
from arma.training.collate import TrainBatch, collate_samples
from arma.training.dataset import CacheDataset
from arma.training.sampler import Bucketing, EpochShuffleSampler
from arma.utils.errors import UserError

SPLITS = ("train", "val", "test")
log = logging.getLogger(__name__)


def used_splits(cfg: DictConfig) -> list[str]:
    """The splits a training run reads: train and val, and test only when it tests (``test=true``)."""
    return [s for s in SPLITS if s in cfg.data.splits and (s != "test" or bool(cfg.get("test", False)))]


def split_caches(cfg: DictConfig) -> dict[str, Path]:
    """Cache folder of each split the run reads; a missing one fails with the command that builds it."""
    return {split: prepared_cache(cfg, split) for split in used_splits(cfg)}


def split_shards(cfg: DictConfig) -> dict[str, int | None]:
    """Shards of each split the run reads as the data config plans them (None: every prepared one)."""
    return {split: planned_shards(cfg, split) for split in used_splits(cfg)}


class ArmaDataModule(L.LightningDataModule):
    """Padded batches of cached samples; shuffling is seeded, so CPU runs repeat exactly."""

    def __init__(self, caches: dict[str, Path], batch_size: int, num_workers: int, seed: int,
                 limit_scenes: dict[str, int | None] | None = None, bucket_batches: int = 0,
                 shards: dict[str, int | None] | None = None):
        super().__init__()
        if isinstance(bucket_batches, bool) or not isinstance(bucket_batches, int) or bucket_batches < 0:
            raise UserError(f"loader.bucket_batches={bucket_batches!r}: must be an integer >= 0 (0 = off)")
        self.caches = caches
        self.batch_size = batch_size
        self.bucket_batches = bucket_batches
        self.num_workers = num_workers
        self.seed = seed
        self.limit_scenes = limit_scenes or {}
        self.shards = shards or {}
        self.datasets: dict[str, CacheDataset] = {}
        self._resume: dict[str, int] = {}  # {"epoch", "batches"} of a mid-epoch checkpoint being resumed

    def setup(self, stage: str | None = None) -> None:
        for split, path in self.caches.items():
            if split not in self.datasets:
                planned = self.shards.get(split)
                self.datasets[split] = data = CacheDataset(path, self.limit_scenes.get(split), planned)
                if planned is not None and data.num_shards < planned:
                    log.warning("%s: %d of the %d shards that data.splits.%s plans are prepared; training reads "
                                "those (run `python prepare.py` with the same data overrides to complete it)",
                                path, data.num_shards, planned, split)

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        if split not in self.datasets:
            raise KeyError(f"data.splits has no {split!r} split")
        data = self.datasets[split]
        bucketing = None
        if self.bucket_batches > 0:
            bucketing = Bucketing(data.agent_counts(), self.batch_size, self.bucket_batches)
        sampler = EpochShuffleSampler(data, self.seed, shuffle, bucketing=bucketing)
        return DataLoader(
            data, batch_size=self.batch_size, sampler=sampler,
            num_workers=self.num_workers, collate_fn=collate_samples, persistent_workers=self.num_workers > 0,
            generator=torch.Generator().manual_seed(self.seed))  # its own: iter() must not draw from the global RNG

    def train_dataloader(self) -> DataLoader:
        loader = self._loader("train", shuffle=True)
        if self._resume:
            loader.sampler.resume_at(self._resume["epoch"], self._resume["batches"] * self.batch_size)
            self._resume = {}
        return loader

    def state_dict(self) -> dict[str, int]:
        """Where training stands in the epoch (saved in every checkpoint, read back by a resume): the sampler's
        epoch and the batches of it already trained on (0 once the epoch's training part is complete)."""
        trainer = getattr(self, "trainer", None)
        if trainer is None:
            return {}
        done = trainer.fit_loop.epoch_loop.batch_progress.current.processed
        if done >= trainer.num_training_batches:
            done = 0
        return {"epoch": trainer.fit_loop.epoch_progress.current.processed, "batches": done}

    def load_state_dict(self, state_dict: dict[str, int]) -> None:
        self._resume = dict(state_dict)

    def transfer_batch_to_device(self, batch: TrainBatch, device: torch.device, dataloader_idx: int) -> TrainBatch:
        """Here rather than in the stages: Lightning warns when a LightningModule beside a DataModule overrides it."""
        return batch.to(device)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)
