"""Synthetic WOMD inputs for tests and benchmarks: scenes as the WOMD reader returns them."""

from __future__ import annotations

import numpy as np

from arma.data.scene import Scene
from arma.data.synthetic import make_scene
from arma.data.womd.from_proto import DIFFICULTY_KEY


def womd_scene(seed: int = 0, **kwargs: object) -> Scene:
    """``make_scene`` plus the tracks-to-predict difficulty (LEVEL_1/LEVEL_2 alternating), read-back exact."""
    scene = make_scene(seed=seed, scenario_id=f"womd{seed:04d}", **kwargs)  # type: ignore[arg-type]
    scene.extras[DIFFICULTY_KEY] = (np.arange(scene.predict_index.size) % 2 + 1).astype(np.int8)  # [M]
    return scene
