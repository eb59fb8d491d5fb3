"""The scenes an evaluation visits: cached samples plus their scene files, split across processes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset

from arma.data.scene import Scene
from arma.evaluation.generate import scene_file
from arma.preprocess.cache import load_sample, sample_files
from arma.training.collate import TrainBatch, collate_samples
from arma.training.dataset import spread
from arma.utils.errors import UserError


@dataclass(frozen=True)
class EvalItem:
    """One scene to evaluate: its cached sample, for the benchmark its target class (-1 = none), and the part of
    the evaluation it belongs to (an evaluation may visit a scene once per part)."""

    sample_path: Path
    scenario_id: str
    target: int = -1
    part: str = ""

    @property
    def key(self) -> str:
        """What identifies the item's record (resume skips items whose key has a record)."""
        return f"{self.part}/{self.scenario_id}" if self.part else self.scenario_id


@dataclass
class EvalBatch:
    batch: TrainBatch
    scenes: list[Scene]
    samples: list[dict[str, np.ndarray]]
    items: list[EvalItem]


def cache_index(cache: Path) -> dict[str, Path]:
    """Scenario id -> cached sample file (sample files are named ``<index>-<scenario id>.npz``)."""
    return {path.stem.partition("-")[2]: path for path in sample_files(cache)}


def split_items(cache: Path, limit: int | None, part: str = "") -> list[EvalItem]:
    """Every scene of a split's cache (``limit`` spread evenly over it)."""
    files = sample_files(cache)
    return [EvalItem(files[i], files[i].stem.partition("-")[2], part=part) for i in spread(len(files), limit)]


def listed_items(cache: Path, listed: Sequence[tuple[str, int]], limit: int | None, source: str,
                 part: str = "") -> list[EvalItem]:
    """The listed (scenario id, target) scenes; one missing from the cache fails naming the list."""
    index = cache_index(cache)
    missing = [sid for sid, _ in listed if sid not in index]
    if missing:
        raise UserError(f"{source}: {len(missing)} listed scenes are not in {cache} (e.g. {missing[0]!r}); the list "
                        "was built from other data: rebuild it with `python evaluate.py eval=decision_list`")
    return [EvalItem(index[listed[i][0]], listed[i][0], listed[i][1], part) for i in spread(len(listed), limit)]


class EvalScenes(Dataset):
    """Items of one process: rank r of W takes items r, r + W, ..."""

    def __init__(self, items: Sequence[EvalItem], rank: int = 0, world_size: int = 1) -> None:
        self.items = list(items)[rank::world_size]

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> tuple[EvalItem, dict[str, np.ndarray], Scene]:
        item = self.items[index]
        sample = load_sample(item.sample_path)
        path = scene_file(item.sample_path)
        scene = Scene.load(path)
        if scene.scenario_id != item.scenario_id or str(sample["scenario_id"]) != item.scenario_id:
            raise UserError(f"{path}: holds scene {scene.scenario_id!r}, its cached sample "
                            f"{sample['scenario_id']!r}, expected {item.scenario_id!r} (rebuild the cache)")
        return item, sample, scene


def collate_eval(rows: Sequence[tuple[EvalItem, dict[str, np.ndarray], Scene]]) -> EvalBatch:
    items, samples, scenes = (list(x) for x in zip(*rows, strict=True))
    return EvalBatch(batch=collate_samples(samples), scenes=scenes, samples=samples, items=items)


def select(batch: EvalBatch, part: str) -> EvalBatch | None:
    """The batch's items of one part, re-collated (None when it has none)."""
    rows = [i for i, item in enumerate(batch.items) if item.part == part]
    if not rows:
        return None
    if len(rows) == len(batch.items):
        return batch
    return collate_eval([(batch.items[i], batch.samples[i], batch.scenes[i]) for i in rows])
