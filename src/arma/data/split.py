"""On-disk layout of a prepared split: shard folders of one ``.npz`` per scene.

``<split>/shard-00003/`` holds the scenes of one unit of work (one simulation,
one TFRecord file) and, written last and atomically, ``_SUCCESS.json`` with the
list of its scene files and its statistics. A shard without that marker is
half-written: readers ignore it and writers redo it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from arma.data.scene import Scene
from arma.utils.atomic import write_json_atomic, write_npz_atomic
from arma.utils.errors import MissingInputError

SUCCESS = "_SUCCESS.json"
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")


def shard_dir(split_dir: str | os.PathLike, index: int) -> Path:
    return Path(split_dir) / f"shard-{index:05d}"


def shard_done(path: str | os.PathLike) -> bool:
    return (Path(path) / SUCCESS).is_file()


def read_shard_summary(path: str | os.PathLike) -> dict[str, Any]:
    with open(Path(path) / SUCCESS) as f:
        return json.load(f)


class ShardWriter:
    """Writes one shard; :meth:`commit` marks it done. Leaving without commit leaves it undone."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.files: list[str] = []
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)

    def write(self, scene: Scene) -> None:
        self.write_arrays(scene.scenario_id, scene.to_arrays())

    def write_arrays(self, stem: str, arrays: Mapping[str, np.ndarray]) -> None:
        """One ``.npz`` member file named after ``stem`` (made safe for file names)."""
        name = f"{len(self.files):05d}-{_UNSAFE.sub('_', stem)[:100]}.npz"
        write_npz_atomic(self.path / name, arrays)
        self.files.append(name)

    def commit(self, stats: dict[str, Any]) -> None:
        write_json_atomic(self.path / SUCCESS, {"scenes": self.files, "stats": stats})


def done_shards(split_dir: str | os.PathLike, count: int | None = None) -> list[Path]:
    """Completed shard folders of a split, in order; with ``count``, only those of shards ``0 .. count - 1``."""
    shards = sorted(p for p in Path(split_dir).glob("shard-*") if shard_done(p))
    if count is None:
        return shards
    return [p for p in shards if _index(p) < count]


def _index(shard: Path) -> float:
    """The index in a ``shard-XXXXX`` folder name (inf for another name)."""
    digits = shard.name[len("shard-"):]
    return int(digits) if digits.isdigit() else float("inf")


def scene_files(split_dir: str | os.PathLike) -> list[Path]:
    """Every scene file of the completed shards of a split, in a fixed order."""
    return shard_members(split_dir)


def shard_members(split_dir: str | os.PathLike, shards: int | None = None) -> list[Path]:
    """Every member file of the completed shards under ``split_dir`` (of the first ``shards`` shards when
    given), in a fixed order."""
    split_dir = Path(split_dir)
    if not split_dir.is_dir():
        raise MissingInputError(f"{split_dir}: no such split folder (run `python prepare.py` first)")
    shards = done_shards(split_dir, shards)
    if not shards:
        raise MissingInputError(f"{split_dir}: no completed shard (no shard-*/{SUCCESS}); "
                                "run `python prepare.py` to (re)generate it")
    return [shard / name for shard in shards for name in read_shard_summary(shard)["scenes"]]


def iter_scenes(split_dir: str | os.PathLike, validate: bool = False) -> Iterator[Scene]:
    """Yield the Scenes of a prepared split folder (``<data_dir>/<dataset>/<split>``)."""
    for path in scene_files(split_dir):
        scene = Scene.load(path)
        if validate:
            scene.validate(source=str(path))
        yield scene
