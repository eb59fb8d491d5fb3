"""The T_env cache of a staged meta run (``stage.env_cache=true``).

A staged run trains the predictor and the injector on a frozen foundation in eval mode, so the environment encoding
T_env of a sample never changes during the run. It is computed once per sample, at the start of the fit, and read
from disk after: one ``.npy`` of float32 [n, T, D] per sample (n: its agents) in ``<split cache>/env-<digest>/``,
where the digest is of the weights T_env is computed by (another environment encoder gets another folder; a run
that trains the temporal layers on a frozen environment encoder keeps its folder across a resume). Writes are
atomic and a file already there is kept, so an interrupted build resumes; every process of a DDP run builds its
share.
"""

from __future__ import annotations

import io
import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from arma.models.foundation import FoundationModel
from arma.training.callbacks import weights_digest
from arma.training.collate import collate_samples
from arma.training.dataset import CacheDataset, env_file
from arma.utils.atomic import write_bytes_atomic

log = logging.getLogger(__name__)

BUILD_BATCH = 4  # samples per encoding batch while building


def env_digest(foundation: FoundationModel) -> str:
    """A short digest of the weights T_env is computed by (the foundation's environment encoder)."""
    return weights_digest(nn.ModuleList(foundation.env_modules()))[:12]


def env_folder(dataset: CacheDataset, digest: str) -> Path:
    return dataset.cache / f"env-{digest}"


def _save(path: Path, env: np.ndarray) -> None:
    buffer = io.BytesIO()
    np.save(buffer, env)
    write_bytes_atomic(path, buffer.getvalue())


@torch.no_grad()
def build_env_cache(foundation: FoundationModel, dataset: CacheDataset, folder: Path, rank: int = 0,
                    world_size: int = 1) -> int:
    """Write the T_env of every sample of ``dataset`` missing from ``folder`` (rank r of W takes every W-th);
    returns how many this process wrote. The environment encoder must be in eval mode (it is frozen)."""
    if any(m.training for m in foundation.env_modules()):
        raise RuntimeError("build_env_cache: the environment encoder must be in eval mode (frozen)")
    missing = [i for i, f in enumerate(dataset.files) if not env_file(folder, f).is_file()][rank::world_size]
    for start in range(0, len(missing), BUILD_BATCH):
        chunk: Sequence[int] = missing[start:start + BUILD_BATCH]
        samples = [dataset.load(i) for i in chunk]
        env = foundation.encode_env(collate_samples(samples).inputs)  # [B, N, T, D]
        for b, i in enumerate(chunk):
            n = samples[b]["agent_type"].shape[0]
            _save(env_file(folder, dataset.files[i]), env[b, :n].float().numpy())
    if missing:
        log.info("T_env cache %s: %d samples encoded", folder, len(missing))
    return len(missing)
