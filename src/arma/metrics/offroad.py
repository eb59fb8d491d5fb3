"""Off-road test of arbitrary boxes against a scene's road edges (the sim-agents map feature, one agent at a time):
the decision benchmark's reasonableness check."""

from __future__ import annotations

import numpy as np
import torch

from arma.data.codes import is_road_edge
from arma.data.scene import Scene
from arma.metrics.realism.map_features import distance_to_road_edge, road_edge_segments


def has_road_edges(scene: Scene) -> bool:
    """Whether the scene has a road-edge polyline of at least two points."""
    return bool((is_road_edge(scene.map_type) & (np.diff(scene.map_offsets) >= 2)).any())


def box_offroad(scene: Scene, boxes: np.ndarray, z: float, height: float) -> np.ndarray:
    """Whether each box (x, y, heading, length, width) [R, F, 5] at height ``z`` (box centre, m) with ``height``
    has a bottom corner beyond a road edge -> bool [R, F]. A scene without road edges fails naming it."""
    if not has_road_edges(scene):
        raise ValueError(f"scene {scene.scenario_id!r}, field 'map_type': no road edges to judge off-road against")
    b = torch.from_numpy(np.ascontiguousarray(boxes, np.float64))  # [R, F, 5]
    r, f = b.shape[:2]
    x, y, heading = b[..., 0][:, None], b[..., 1][:, None], b[..., 2][:, None]  # [R, 1, F]
    length, width = b[0, :, 3][None], b[0, :, 4][None]  # [1, F]: one object's size over the frames
    dist = distance_to_road_edge(x, y, torch.full_like(x, z), heading, length, width,
                                 torch.full_like(length, height), torch.ones(r, 1, f, dtype=torch.bool),
                                 road_edge_segments(scene))  # [R, 1, F]
    return (dist[:, 0] > 0).numpy()
