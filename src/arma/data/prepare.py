"""`python prepare.py`: dispatch to the data source named by ``data.source``."""

from __future__ import annotations

import importlib
import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from arma.preprocess import cache as preprocess_cache
from arma.utils.atomic import write_json_atomic
from arma.utils.errors import UserError

log = logging.getLogger(__name__)

# data.source -> module with ``prepare_split(cfg, split, out_dir) -> dict`` and ``check_config(cfg)``.
SOURCES = {"sumo": "arma.data.sumo.prepare", "womd": "arma.data.womd.prepare"}


def source_module(cfg: DictConfig) -> Any:
    name = cfg.data.get("source")
    if name not in SOURCES:
        raise UserError(f"data.source={name!r} is not one of {sorted(SOURCES)}")
    return importlib.import_module(SOURCES[name])


def planned_shards(cfg: DictConfig, split: str) -> int | None:
    """Shards of ``split`` the data config plans (a prefix of the prepared ones), or None where the source's
    shards are whatever files it finds (WOMD)."""
    count = getattr(source_module(cfg), "planned_shards", None)
    return None if count is None else count(cfg, split)


def dataset_dir(cfg: DictConfig) -> Path:
    return Path(cfg.paths.data_dir) / cfg.data.name


def run_prepare(cfg: DictConfig) -> dict[str, Any]:
    """Prepare every split of ``cfg.data.splits``; returns and writes the summary per split."""
    module = source_module(cfg)
    module.check_config(cfg)
    if cfg.preprocess.enabled:
        preprocess_cache.check_config(cfg)
    summary: dict[str, Any] = {}
    for split in cfg.data.splits:
        out_dir = dataset_dir(cfg) / split
        summary[split] = module.prepare_split(cfg, split, out_dir)
        if cfg.preprocess.enabled:
            summary[split]["cache"] = preprocess_cache.build_cache(cfg, out_dir)
        write_json_atomic(out_dir / summary_name(cfg), summary[split])
        log.info("%s/%s: %s", cfg.data.name, split, _headline(summary[split]))
    return summary


def summary_name(cfg: DictConfig) -> str:
    """``summary.json``, or ``summary-<i>-of-<n>.json`` when machines split the work (``data.shard=i/n``)."""
    shard = str(cfg.data.get("shard", "0/1"))
    if shard == "0/1":
        return "summary.json"
    i, n = shard.split("/")
    return f"summary-{i}-of-{n}.json"


def _headline(split_summary: dict[str, Any]) -> str:
    keys = ("scenes", "shards", "skipped_shards", "seconds", "scenes_per_second")
    return ", ".join(f"{k}={split_summary[k]}" for k in keys if k in split_summary)
