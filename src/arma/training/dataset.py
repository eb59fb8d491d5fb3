"""Map-style dataset over a preprocessing cache (one ``.npz`` sample per scene)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from torch.utils.data import Dataset

from arma.preprocess.cache import load_sample, sample_files


class CacheDataset(Dataset):
    """Samples of one split's cache, in the cache's fixed order (``limit`` keeps the first ones)."""

    def __init__(self, cache: str | Path, limit: int | None = None):
        self.cache = Path(cache)
        self.files = sample_files(self.cache)
        if limit is not None:
            self.files = self.files[:limit]
        if not self.files:
            raise FileNotFoundError(f"{self.cache}: cache has no samples")

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, index: int) -> dict[str, np.ndarray]:
        return load_sample(self.files[index])
