"""``write_scenarios``: Scenes -> WOMD Scenario TFRecord file (fixtures, export)."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator

from arma.data.scene import Scene
from arma.data.womd.tfrecord import write_records
from arma.data.womd.to_proto import scene_to_scenario


def write_scenarios(path: str | os.PathLike, scenes: Iterable[Scene], gzip: bool = False,
                    validate: bool = True) -> int:
    """Write one serialized Scenario per scene (atomically); returns the number written.

    ``read_scenarios`` gives the scenes back exactly (``Scene.equals``) when their invalid
    states are zero and their extras are just ``womd_predict_difficulty`` (the reader always
    sets it; other extras are not written).
    ``validate=False`` writes scenes that fail ``Scene.validate`` (for bad-input fixtures).
    """
    def records() -> Iterator[bytes]:
        for scene in scenes:
            if validate:
                scene.validate(source=str(path))
            yield scene_to_scenario(scene).SerializeToString()

    return write_records(path, records(), gzip=gzip)
