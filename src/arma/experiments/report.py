"""``python tables.py``: find the runs, build the tables, write and print them."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from arma.experiments.records import find_runs
from arma.experiments.table_specs import TABLES
from arma.experiments.tables import build_tables, markdown, write_tables
from arma.utils.errors import MissingInputError, UserError

log = logging.getLogger(__name__)


def run_tables(cfg: DictConfig) -> dict[str, Any]:
    root = Path(str(cfg.root))
    if not root.is_dir():
        raise MissingInputError(f"root={root}: no such folder (run the chain first: make paper, or pass root=)")
    names = {t.name: t for t in TABLES}
    unknown = [n for n in cfg.tables if n not in names]
    if unknown:
        raise UserError(f"tables: {unknown[0]!r} is no table (known: {sorted(names)})")
    found = find_runs(root)
    built = build_tables([names[n] for n in cfg.tables], found, str(cfg.dataset))
    paths = write_tables(built, Path(str(cfg.out)), root, cfg.get("caption"))
    print("\n".join(markdown(t) for t in built))
    log.info("%d evaluation runs (%d duplicates ignored, %d unreadable) -> %s", len(found.runs),
             len(found.duplicates), len(found.unreadable), paths["md"])
    return {"runs": len(found.runs), "paths": {k: str(v) for k, v in paths.items()}}
