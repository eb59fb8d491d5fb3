"""The preprocessing cache: one ``.npz`` sample per scene, in shards mirroring the scene shards.

``<split>/cache-<key>/shard-XXXXX/`` with ``_SUCCESS.json`` markers, where
``key`` hashes the ``tokens``, ``labels`` and ``preprocess`` config and the labeler's version
(:data:`arma.labels.LABELER_VERSION`): changing any of them writes a new cache beside the old one instead of
mixing the two.
The resolved config is saved as ``cache-<key>/config.yaml``.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from arma.data.parallel import run_jobs
from arma.data.scene import Scene
from arma.data.split import SUCCESS, ShardWriter, done_shards, read_shard_summary, shard_done, shard_members
from arma.kinematics import ActionVocab, tokens_config
from arma.labels import label_config
from arma.labels import labeler as _labeler
from arma.preprocess.map_tokens import MapTokenConfig
from arma.preprocess.sample import SelectionConfig, build_samples
from arma.utils.atomic import write_bytes_atomic
from arma.utils.errors import MissingInputError, UserError

CACHE_GROUPS = ("tokens", "labels", "preprocess")
# Bump when the sample format or an algorithm behind it changes, so old caches are not reused.
CACHE_FORMAT_VERSION = 1


def cache_config(cfg: DictConfig) -> DictConfig:
    """The part of the config a cache depends on."""
    groups = {g: OmegaConf.to_container(cfg[g], resolve=True) for g in CACHE_GROUPS}
    return OmegaConf.create({"format_version": CACHE_FORMAT_VERSION, "labeler_version": _labeler.LABELER_VERSION,
                             **groups})


def cache_key(cfg: DictConfig) -> str:
    return hashlib.sha1(OmegaConf.to_yaml(cache_config(cfg)).encode()).hexdigest()[:10]


def cache_dir(split_dir: str | Path, cfg: DictConfig) -> Path:
    return Path(split_dir) / f"cache-{cache_key(cfg)}"


def prepared_cache(cfg: DictConfig, split: str) -> Path:
    """The cache folder of ``split`` of ``cfg.data`` for this config; a missing one fails with the command that
    builds it."""
    path = cache_dir(Path(cfg.paths.data_dir) / cfg.data.name / split, cfg)
    if not path.is_dir():
        raise MissingInputError(
            f"{path}: no preprocessing cache for data={cfg.data.name} with this tokens/labels/preprocess config "
            f"(key {cache_key(cfg)}); build it with `python prepare.py data={cfg.data.name}` and the same "
            "paths.data_dir / tokens.* / labels.* / preprocess.* overrides")
    return path


def check_config(cfg: DictConfig) -> None:
    """Build every typed config once so a bad key fails before any work."""
    _Pipeline.from_yaml(OmegaConf.to_yaml(cache_config(cfg)))


@dataclass
class _Pipeline:
    vocab: ActionVocab
    tokens: Any
    labels: Any
    map: MapTokenConfig
    selection: SelectionConfig
    batch_scenes: int

    @classmethod
    def from_yaml(cls, text: str) -> _Pipeline:
        c = OmegaConf.create(text)
        tokens = tokens_config(c.tokens)
        p = c.preprocess
        if p.batch_scenes < 1:
            raise UserError(f"preprocess.batch_scenes={p.batch_scenes} must be >= 1")
        return cls(ActionVocab.from_config(tokens.vocab), tokens, label_config(OmegaConf.to_container(c.labels)),
                   MapTokenConfig(**p.map), SelectionConfig(int(p.max_agents)), int(p.batch_scenes))


@dataclass(frozen=True)
class _CacheJob:
    scene_shard: str
    out: str
    cfg_yaml: str
    overwrite: bool


def build_cache(cfg: DictConfig, split_dir: Path) -> dict[str, Any]:
    """Samples for every completed scene shard of ``split_dir``; returns the cache summary."""
    start = time.perf_counter()
    out_root = cache_dir(split_dir, cfg)
    write_bytes_atomic(out_root / "config.yaml", OmegaConf.to_yaml(cache_config(cfg)).encode())
    text = OmegaConf.to_yaml(cache_config(cfg))
    jobs = [_CacheJob(str(s), str(out_root / s.name), text, bool(cfg.overwrite)) for s in done_shards(split_dir)]
    results = run_jobs(_run_cache_job, jobs, int(cfg.num_workers), desc=f"cache/{split_dir.name}")
    seconds = time.perf_counter() - start
    samples = sum(r["samples"] for r in results)
    fresh = [r for r in results if not r.get("reused")]
    new = sum(r["samples"] for r in fresh)
    return {"cache_dir": out_root.name, "samples": samples, "shards": len(results),
            "skipped_shards": len(results) - len(fresh), "seconds": round(seconds, 2),
            "samples_per_second": round(new / seconds, 2) if fresh else None}


def _run_cache_job(job: _CacheJob) -> dict[str, Any]:
    import torch

    marker = (Path(job.scene_shard) / SUCCESS).read_bytes()  # the scene shard's member list and statistics
    source = hashlib.sha1(marker).hexdigest()[:16]  # what this cache shard is built from
    if shard_done(job.out) and not job.overwrite:
        stats = read_shard_summary(job.out)["stats"]
        if stats.get("scene_digest") == source:  # else the scene shard was regenerated since: rebuild
            return {**stats, "reused": True}
    torch.set_num_threads(1)
    pipe = _Pipeline.from_yaml(job.cfg_yaml)
    files = [Path(job.scene_shard) / name for name in json.loads(marker)["scenes"]]
    writer = ShardWriter(job.out)
    for i in range(0, len(files), pipe.batch_scenes):
        scenes = [Scene.load(f) for f in files[i:i + pipe.batch_scenes]]
        for sample in build_samples(scenes, pipe.vocab, pipe.tokens, pipe.labels, pipe.map, pipe.selection):
            writer.write_arrays(str(sample["scenario_id"]), sample)
    stats = {"samples": len(writer.files), "scene_shard": Path(job.scene_shard).name, "scene_digest": source}
    writer.commit(stats)
    return stats


def sample_files(cache: str | Path, shards: int | None = None) -> list[Path]:
    """Sample files of a cache folder (of its first ``shards`` shards when given), in a fixed order."""
    return shard_members(cache, shards)


def load_sample(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def sample_agents(path: str | Path) -> int:
    """Agents (N) of one cached sample, reading only its ``agent_type`` member."""
    with np.load(path, allow_pickle=False) as z:
        return int(z["agent_type"].shape[0])


def iter_samples(cache: str | Path) -> Iterator[dict[str, np.ndarray]]:
    for path in sample_files(cache):
        yield load_sample(path)
