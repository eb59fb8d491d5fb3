"""Interaction features: signed distance to the nearest object (hence collisions) and time to collision.

Objects are 2D boxes with rounded corners: each box is shrunk by ``0.35 * min(length, width)``
on every side and the shrink is added back as a radius, so the signed distance of two objects is
the signed distance of their shrunk rectangles minus both radii. The rectangles' signed distance
is the separating-axis overlap (negative) when they intersect, else the Euclidean distance
between them, the smallest distance of a corner of either one to the other — the value the
official code gets from the origin's distance to their Minkowski difference.

Only pairs that can matter are computed exactly: pairs whose bounding circles are farther apart
than ``beyond`` (distances past the histogram's range all land in its last bin) and, for time to
collision, objects too far ahead to be reached within 5 s.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from arma.metrics.realism.features import linear_speed

CORNER_ROUNDING = 0.7
FAR = 1e10  # distance reported when no other valid object is near enough (or at all)
MAX_HEADING_DIFF = math.radians(75.0)
MAX_HEADING_DIFF_SMALL_OVERLAP = math.radians(10.0)
SMALL_OVERLAP = 0.5  # m
MAX_TTC = 5.0  # s


def _half_extent(half_l: Tensor, half_w: Tensor, cos_d: Tensor, sin_d: Tensor) -> Tensor:
    """Half the projection of a box onto an axis at angle d from its heading."""
    return half_l * cos_d.abs() + half_w * sin_d.abs()


def _corners(cx: Tensor, cy: Tensor, cos_h: Tensor, sin_h: Tensor, half_l: Tensor,
             half_w: Tensor) -> tuple[Tensor, Tensor]:
    """Corner coordinates [..., 4] of boxes given by [...] tensors."""
    a = torch.stack([half_l, -half_l, -half_l, half_l], dim=-1)
    b = torch.stack([half_w, half_w, -half_w, -half_w], dim=-1)
    return (cx[..., None] + cos_h[..., None] * a - sin_h[..., None] * b,
            cy[..., None] + sin_h[..., None] * a + cos_h[..., None] * b)


def _corners_to_box(px: Tensor, py: Tensor, cx: Tensor, cy: Tensor, cos_h: Tensor, sin_h: Tensor, half_l: Tensor,
                    half_w: Tensor) -> Tensor:
    """Smallest distance of corners [P, 4] to filled boxes [P] (0 if one is inside) -> [P]."""
    dx, dy = px - cx[:, None], py - cy[:, None]
    u = ((cos_h[:, None] * dx + sin_h[:, None] * dy).abs() - half_l[:, None]).clamp_min(0)
    v = ((cos_h[:, None] * dy - sin_h[:, None] * dx).abs() - half_w[:, None]).clamp_min(0)
    return (u * u + v * v).amin(dim=-1).sqrt()


def box_signed_distance(x1: Tensor, y1: Tensor, h1: Tensor, l1: Tensor, w1: Tensor,
                        x2: Tensor, y2: Tensor, h2: Tensor, l2: Tensor, w2: Tensor) -> Tensor:
    """Signed distance between rectangles (negative: penetration depth). Inputs [P] -> [P]."""
    c1, s1, c2, s2 = torch.cos(h1), torch.sin(h1), torch.cos(h2), torch.sin(h2)
    hl1, hw1, hl2, hw2 = l1 / 2, w1 / 2, l2 / 2, w2 / 2
    dx, dy = x2 - x1, y2 - y1
    cos_d, sin_d = c1 * c2 + s1 * s2, s2 * c1 - c2 * s1  # heading 2 relative to heading 1
    sep = torch.maximum(  # separation along each box's two axes
        torch.maximum((c1 * dx + s1 * dy).abs() - hl1 - _half_extent(hl2, hw2, cos_d, sin_d),
                      (c1 * dy - s1 * dx).abs() - hw1 - _half_extent(hl2, hw2, sin_d, cos_d)),
        torch.maximum((c2 * dx + s2 * dy).abs() - hl2 - _half_extent(hl1, hw1, cos_d, sin_d),
                      (c2 * dy - s2 * dx).abs() - hw2 - _half_extent(hl1, hw1, sin_d, cos_d)))
    gap = torch.minimum(_corners_to_box(*_corners(x1, y1, c1, s1, hl1, hw1), x2, y2, c2, s2, hl2, hw2),
                        _corners_to_box(*_corners(x2, y2, c2, s2, hl2, hw2), x1, y1, c1, s1, hl1, hw1))
    return torch.where(sep < 0, sep, gap)


def _center_distance(x: Tensor, y: Tensor, eval_index: Tensor) -> Tensor:
    """Distance between the centres of each evaluated object and every object. [S, A, T] -> [S, E, A, T]."""
    return torch.hypot(x[:, None] - x[:, eval_index, None], y[:, None] - y[:, eval_index, None])


def _not_self(eval_index: Tensor, num_objects: int) -> Tensor:
    mask = torch.ones(eval_index.shape[0], num_objects, 1, dtype=torch.bool)  # [E, A, 1]
    mask[torch.arange(eval_index.shape[0]), eval_index] = False
    return mask


def distance_to_nearest_object(x: Tensor, y: Tensor, heading: Tensor, length: Tensor, width: Tensor, valid: Tensor,
                               eval_index: Tensor, beyond: float | None = None) -> Tensor:
    """Signed distance of each evaluated object to the nearest other valid object (FAR if none).

    x, y, heading, valid [S, A, T]; length, width [A, T]; eval_index [E] -> float64 [S, E, T].
    With ``beyond``, distances of at least ``beyond`` may be reported as FAR.
    """
    radius = torch.minimum(length, width) * (CORNER_ROUNDING / 2)  # [A, T]
    box_l, box_w = length - 2 * radius, width - 2 * radius
    mask = valid[:, eval_index, None] & valid[:, None] & _not_self(eval_index, x.shape[1])  # [S, E, A, T]
    if beyond is not None:
        circle = torch.hypot(length, width) / 2  # [A, T], encloses the rounded box
        reach = circle[eval_index, None] + circle[None] + beyond  # [E, A, T]
        mask &= _center_distance(x, y, eval_index) < reach
    s, e, a, t = mask.nonzero(as_tuple=True)  # (sample, evaluated, other, step) of each pair
    i = eval_index[e]
    dist = box_signed_distance(x[s, i, t], y[s, i, t], heading[s, i, t], box_l[i, t], box_w[i, t],
                               x[s, a, t], y[s, a, t], heading[s, a, t], box_l[a, t], box_w[a, t])
    dist = dist - radius[i, t] - radius[a, t]
    out = torch.full((x.shape[0], eval_index.shape[0], x.shape[2]), FAR, dtype=x.dtype)
    flat = (s * eval_index.shape[0] + e) * x.shape[2] + t
    return out.view(-1).scatter_reduce(0, flat, dist, "amin").view(out.shape)


def time_to_collision(x: Tensor, y: Tensor, heading: Tensor, length: Tensor, width: Tensor, valid: Tensor,
                      eval_index: Tensor, dt: float) -> Tensor:
    """Seconds until each evaluated object reaches the valid object it follows at constant speeds, capped at 5.

    x, y, heading, valid [S, A, T+1] from the step before the first wanted one (speeds are central
    differences); length, width [A, T+1] likewise -> float64 [S, E, T]. The followed object is the
    nearest ahead (within 75 degrees of heading, overlapping laterally); heading differences are
    not wrapped (as the official code).
    """
    speed = linear_speed(x, y, torch.zeros_like(x), dt)[..., 1:]  # [S, A, T], NaN at the last step
    x, y, heading, valid = x[..., 1:], y[..., 1:], heading[..., 1:], valid[..., 1:]
    length, width = length[..., 1:], width[..., 1:]
    circle = torch.hypot(length, width).amax() / 2
    ego_speed = speed[:, eval_index]  # [S, E, T]
    # An object farther than this cannot be reached within MAX_TTC (see the module docstring).
    reach = torch.hypot(MAX_TTC * ego_speed + length[eval_index] / 2 + circle, width[eval_index] / 2 + circle)
    mask = valid[:, None] & _not_self(eval_index, x.shape[1]) & (_center_distance(x, y, eval_index)
                                                                 < reach[:, :, None])
    s, e, a, t = mask.nonzero(as_tuple=True)  # (sample, evaluated, other, step) of each pair
    i = eval_index[e]
    yaw = heading[s, i, t]
    yaw_diff = (heading[s, a, t] - yaw).abs()
    cos_d, sin_d = torch.cos(yaw_diff).abs(), torch.sin(yaw_diff).abs()
    half_l, half_w = length[a, t] / 2, width[a, t] / 2
    long_offset = half_l * cos_d + half_w * sin_d
    lat_offset = half_l * sin_d + half_w * cos_d
    dx, dy = x[s, a, t] - x[s, i, t], y[s, a, t] - y[s, i, t]
    cos_h, sin_h = torch.cos(yaw), torch.sin(yaw)
    long_distance = cos_h * dx + sin_h * dy - length[i, t] / 2 - long_offset
    lat_overlap = (cos_h * dy - sin_h * dx).abs() - width[i, t] / 2 - lat_offset
    following = ((long_distance > 0) & (yaw_diff <= MAX_HEADING_DIFF) & (lat_overlap < 0)
                 & ((lat_overlap < -SMALL_OVERLAP) | (yaw_diff <= MAX_HEADING_DIFF_SMALL_OVERLAP)))
    s, e, a, t, long_distance = s[following], e[following], a[following], t[following], long_distance[following]
    shape = (x.shape[0], eval_index.shape[0], x.shape[2])
    flat = (s * shape[1] + e) * shape[2] + t
    gap = torch.full(shape, math.inf, dtype=x.dtype).view(-1).scatter_reduce(0, flat, long_distance, "amin")
    # The followed object: the nearest, the first in object order among equals (the official argmin).
    first = torch.where(long_distance <= gap[flat], a, x.shape[1])
    ahead = torch.full(shape, x.shape[1], dtype=torch.int64).view(-1).scatter_reduce(0, flat, first, "amin")
    gap, ahead = gap.view(shape), ahead.view(shape)
    ahead_speed = speed.gather(1, ahead.clamp_max(x.shape[1] - 1))  # [S, E, T]
    rel_speed = ego_speed - ahead_speed
    ttc = torch.where(rel_speed > 0, torch.clamp(gap / rel_speed, max=MAX_TTC), MAX_TTC)
    return torch.where(torch.isfinite(gap), ttc, MAX_TTC)
