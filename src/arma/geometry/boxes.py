"""Oriented boxes: corners and pairwise overlap by the separating-axis test."""

from __future__ import annotations

import numpy as np


def box_corners(x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: np.ndarray,
                width: np.ndarray) -> np.ndarray:
    """Corners of oriented boxes, counter-clockwise. Inputs [...] → [..., 4, 2]."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = length / 2, width / 2
    dx = np.stack([hl, -hl, -hl, hl], axis=-1)  # [..., 4] along the body axis
    dy = np.stack([hw, hw, -hw, -hw], axis=-1)
    cx = x[..., None] + dx * c[..., None] - dy * s[..., None]
    cy = y[..., None] + dx * s[..., None] + dy * c[..., None]
    return np.stack([cx, cy], axis=-1)


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether box corner sets overlap. ``a``, ``b``: [..., 4, 2] → bool [...]."""
    overlap = np.ones(np.broadcast_shapes(a.shape[:-2], b.shape[:-2]), bool)
    for box in (a, b):
        edges = np.roll(box, -1, axis=-2) - box  # [..., 4, 2]
        axes = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)[..., :2, :]  # two axes per rectangle
        pa = np.einsum("...kd,...jd->...kj", axes, a)  # [..., 2, 4]
        pb = np.einsum("...kd,...jd->...kj", axes, b)
        separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))  # [..., 2]
        overlap &= ~separated.any(-1)
    return overlap
