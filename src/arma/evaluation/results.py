"""Per-scene results written as they come (one JSON line per scene, one file per process), so an interrupted
evaluation resumes where it stopped; and the run's summary files."""

from __future__ import annotations

import csv
import io
import json
import logging
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from arma.utils.atomic import write_bytes_atomic
from arma.utils.errors import UserError

log = logging.getLogger(__name__)

PER_SCENE_DIR = "per_scene"
IDENTITY_FILE = "eval_identity.json"


def check_identity(out: Path, identity: Mapping[str, Any]) -> None:
    """Record what the run evaluates; a run directory holding results of another checkpoint or eval config
    refuses to resume into it (naming the differing key)."""
    path = out / IDENTITY_FILE
    if path.is_file():
        old = json.loads(path.read_text())
        differ = sorted(k for k in set(old) | set(identity) if old.get(k) != identity.get(k))
        if differ:
            raise UserError(f"{path}: this run directory holds results of another evaluation ({differ[0]}: "
                            f"{old.get(differ[0])!r} there, {identity.get(differ[0])!r} now); use a new "
                            "hydra.run.dir")
        return
    write_bytes_atomic(path, (json.dumps(dict(identity), indent=1, sort_keys=True) + "\n").encode())


def read_done(out: Path) -> tuple[list[dict[str, Any]], int]:
    """Records of every process's per-scene file, and the number of torn last lines skipped (a killed write)."""
    records: list[dict[str, Any]] = []
    torn = 0
    for path in sorted((out / PER_SCENE_DIR).glob("rank-*.jsonl")):
        for line in path.read_text().splitlines():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                torn += 1
    seen: dict[str, dict[str, Any]] = {r["key"]: r for r in records}
    return list(seen.values()), torn


class SceneLog:
    """Appends records to ``per_scene/rank-<r>.jsonl``, each line flushed and synced before the next scene."""

    def __init__(self, out: Path, rank: int) -> None:
        self.path = out / PER_SCENE_DIR / f"rank-{rank}.jsonl"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._torn_tail()

    def _torn_tail(self) -> None:
        """Drop a partial last line left by a killed process, so appending starts on a fresh line."""
        if not self.path.is_file():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            write_bytes_atomic(self.path, data[:data.rfind(b"\n") + 1])

    def write(self, records: Iterable[Mapping[str, Any]]) -> None:
        with open(self.path, "a") as f:
            for record in records:
                f.write(json.dumps(record, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())


def flat_rows(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Records with only their scalar fields (what per_scene.csv holds)."""
    return [{k: v for k, v in r.items() if isinstance(v, str | int | float | bool) or v is None} for r in records]


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    keys = sorted({k for row in rows for k in row})
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys)
    writer.writeheader()
    writer.writerows(rows)
    write_bytes_atomic(path, buf.getvalue().encode())
