"""Map-style dataset over a preprocessing cache (one ``.npz`` sample per scene)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from torch.utils.data import Dataset

from arma.preprocess.cache import load_sample, sample_agents, sample_files
from arma.utils.errors import MissingInputError


def spread(count: int, limit: int | None) -> list[int]:
    """``limit`` indices spread evenly over ``range(count)`` (all of them without a limit): every part of the
    split is represented, e.g. every road network of a SUMO split, whose shards follow the networks."""
    if limit is None or limit >= count:
        return list(range(count))
    return [i * count // limit for i in range(limit)]


def env_file(folder: Path, sample: Path) -> Path:
    """Where the T_env of cached sample ``sample`` (``<shard>/<name>.npz``) lies in a T_env cache ``folder``."""
    return folder / f"{sample.parent.name}-{sample.stem}.npy"


class CacheDataset(Dataset):
    """Samples of one split's cache, in the cache's fixed order; ``shards`` keeps the first that many shards
    (the split the data config plans), ``limit`` then keeps that many samples, spread evenly."""

    def __init__(self, cache: str | Path, limit: int | None = None, shards: int | None = None):
        self.cache = Path(cache)
        files = sample_files(self.cache, shards)
        self.num_shards = len({f.parent for f in files})  # shards present (a planned one may be missing)
        self.files = [files[i] for i in spread(len(files), limit)]
        if not self.files:
            raise MissingInputError(f"{self.cache}: cache has no samples")
        self._agents: list[int] | None = None
        self.env_dir: Path | None = None  # a T_env cache (training.env_cache): samples then carry "env" [n, T, D]

    def __len__(self) -> int:
        return len(self.files)

    def agent_counts(self) -> list[int]:
        """Agents per sample, in index order (read once; the bucketing sampler's sizes)."""
        if self._agents is None:
            self._agents = [sample_agents(f) for f in self.files]
        return self._agents

    def load(self, index: int) -> dict[str, np.ndarray]:
        """The cached sample ``index`` as stored."""
        return load_sample(self.files[index])

    def __getitem__(self, index: int) -> dict[str, np.ndarray]:
        sample = self.load(index)
        if self.env_dir is not None:
            sample["env"] = np.load(env_file(self.env_dir, self.files[index]))
        return sample
