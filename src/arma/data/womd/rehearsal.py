"""A WOMD-format rehearsal dataset from prepared SUMO scenes: Scenario TFRecords laid out as WOMD's
``scenario/`` folder (``training/training.tfrecord-00000-of-00004``, ``validation/...``, ``testing/...``), some files
gzip-compressed, 16-hex-digit scenario ids, object ids drawn like WOMD's, none of the SUMO ``extras`` (no simulator
truth), the testing split history only (1 s and the current frame, as WOMD's hides the future), so that
``prepare.py data=womd`` and everything after it run on the WOMD path without WOMD.

Written by :func:`write_rehearsal` (``scripts/make_womd_rehearsal.py OUT_DIR``)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from arma.data.scene import Scene
from arma.data.split import iter_scenes
from arma.data.womd.from_proto import DIFFICULTY_KEY
from arma.data.womd.writer import write_scenarios
from arma.utils.atomic import write_json_atomic
from arma.utils.errors import MissingInputError

# SUMO split -> (WOMD folder and file stem, files it is written to).
SPLITS: Mapping[str, tuple[str, int]] = {"train": ("training", 4), "val": ("validation", 3), "test": ("testing", 2)}
HISTORY_ONLY = ("testing",)  # WOMD folders whose scenarios end at the current frame
MAX_OBJECT_ID = 4000  # WOMD object ids are small positive ints (track ids of one segment)
MANIFEST = "rehearsal.json"


def womd_scenario_id(sumo_id: str) -> str:
    """A WOMD-style scenario id (16 lowercase hex digits), stable for a SUMO scene id."""
    return hashlib.sha256(sumo_id.encode()).hexdigest()[:16]


def as_womd(scene: Scene) -> Scene:
    """``scene`` as a WOMD record would give it: a WOMD-style id, distinct object ids in [1, MAX_OBJECT_ID),
    no SUMO extras (only the tracks-to-predict difficulty, LEVEL_1)."""
    scenario_id = womd_scenario_id(scene.scenario_id)
    rng = np.random.default_rng(int(scenario_id, 16))
    ids = rng.choice(np.arange(1, MAX_OBJECT_ID), size=scene.num_agents, replace=False).astype(np.int64)  # [N]
    difficulty = np.ones(scene.predict_index.shape, np.int8)  # [M] LEVEL_1
    return dataclasses.replace(scene, scenario_id=scenario_id, agent_id=ids, extras={DIFFICULTY_KEY: difficulty})


def history_only(scene: Scene) -> Scene:
    """``scene`` cut after its current frame, as WOMD's testing scenarios are (the future hidden)."""
    end = scene.current_index + 1
    return dataclasses.replace(scene, timestamps=scene.timestamps[:end], agent_state=scene.agent_state[:, :end],
                               agent_valid=scene.agent_valid[:, :end], signal_state=scene.signal_state[:end])


def file_name(folder: str, index: int, count: int) -> str:
    """WOMD's file name, e.g. ``training.tfrecord-00001-of-00004``."""
    return f"{folder}.tfrecord-{index:05d}-of-{count:05d}"


def write_split(scenes: list[Scene], out_dir: Path, folder: str, files: int) -> list[dict[str, Any]]:
    """The scenes spread over ``files`` files of ``out_dir/folder``; odd-numbered files gzip-compressed."""
    bounds = np.linspace(0, len(scenes), files + 1).round().astype(int)  # [files+1]
    cut = history_only if folder in HISTORY_ONLY else (lambda scene: scene)
    written = []
    for i in range(files):
        path = out_dir / folder / file_name(folder, i, files)
        part = [cut(as_womd(s)) for s in scenes[bounds[i]:bounds[i + 1]]]
        count = write_scenarios(path, part, gzip=i % 2 == 1)
        written.append({"file": str(path.relative_to(out_dir)), "scenes": count, "gzip": i % 2 == 1})
    return written


def write_rehearsal(sumo_dir: Path, out_dir: Path, splits: Iterable[str] = tuple(SPLITS)) -> dict[str, Any]:
    """Write the WOMD-format files of the prepared SUMO dataset ``sumo_dir`` (``<data_dir>/<name>``) under
    ``out_dir`` (the ``scenario/`` folder to pass as ``data.raw_dir``); returns and writes the manifest."""
    manifest: dict[str, Any] = {"source": str(sumo_dir), "splits": {}}
    for split in splits:
        if not (sumo_dir / split).is_dir():
            raise MissingInputError(f"{sumo_dir / split}: no such prepared SUMO split (run `python prepare.py "
                                    "data=sumo_demo` first)")
        folder, files = SPLITS[split]
        scenes = list(iter_scenes(sumo_dir / split))
        manifest["splits"][folder] = write_split(scenes, out_dir, folder, files)
    write_json_atomic(out_dir / MANIFEST, manifest)
    return manifest


def read_manifest(out_dir: Path) -> dict[str, Any] | None:
    """The manifest of a finished rehearsal dataset under ``out_dir``, or None."""
    path = out_dir / MANIFEST
    return json.loads(path.read_text()) if path.is_file() else None
