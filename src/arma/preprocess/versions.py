"""The versions of the data a model reads: what a release checkpoint records of its training data, and what a
prepared dataset is now, so that loading one on the other can say where they differ."""

from __future__ import annotations

import hashlib
from typing import Any

from omegaconf import DictConfig, OmegaConf

from arma.data.sumo.map_build import MAP_VERSION
from arma.labels.labeler import LABELER_VERSION
from arma.preprocess.cache import CACHE_FORMAT_VERSION, cache_key

VERSION_KEYS = ("data", "cache_key", "labeler_version", "cache_format_version", "scenes_config_sha1", "map_version")
MAP_VERSIONS = {"sumo": MAP_VERSION}  # scene sources whose maps arma builds (WOMD maps come as they are)


def data_versions(cfg: DictConfig) -> dict[str, Any]:
    """What the samples of ``cfg`` depend on: the data name, the preprocessing cache key (tokens / labels /
    preprocess config, cache format, labeler version), the labeler and cache format versions, and a digest of the
    data config (the scenes) and, for SUMO scenes, the version of the map builder."""
    data = OmegaConf.to_yaml(cfg.data, resolve=True)
    return {"data": str(cfg.data.name), "cache_key": cache_key(cfg), "labeler_version": LABELER_VERSION,
            "cache_format_version": CACHE_FORMAT_VERSION,
            "scenes_config_sha1": hashlib.sha1(data.encode()).hexdigest()[:10],
            "map_version": MAP_VERSIONS.get(str(cfg.data.source))}


def version_mismatch(trained: dict[str, Any], prepared: dict[str, Any]) -> list[str]:
    """The versions that differ between the data a checkpoint was trained on and the prepared data, as
    ``key: trained on a, prepared b``."""
    return [f"{k}: trained on {trained.get(k)!r}, prepared {prepared.get(k)!r}" for k in VERSION_KEYS
            if k in trained and trained.get(k) != prepared.get(k)]
