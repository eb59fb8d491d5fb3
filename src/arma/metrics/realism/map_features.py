"""Map features: signed distance of each object's box to the road edge (positive: off-road).

Road edges run with the road on their left. Each bottom corner of an object's box takes the
nearest road-edge segment, where "nearest" stretches altitude differences by 3 (so an edge on an
overpass is not picked); the corner's distance is the 2D distance to that segment, signed by the
side it lies on, with the neighbouring segment deciding around a segment's ends (convex or
concave joints). The box's distance is the largest of its corners'. Polylines whose ends are
within 1 m are closed loops; as in the official code, only the longest edges (those needing no
padding) wrap around their ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from arma.data.codes import is_road_edge
from arma.data.scene import Scene
from arma.metrics.realism.spatial import Key, SegmentIndex, segment_samples

Z_STRETCH = 3.0
CYCLIC_TOLERANCE_M2 = 1.0
FAR = 1e10
SAMPLE_SPACING = 1.0  # m between the k-d tree samples of a segment


@dataclass
class Segments:
    """Polyline segments in the official order (polyline by polyline), with their neighbours."""

    start: Tensor  # float64 [K, 3]
    end: Tensor  # float64 [K, 3]
    prior: Tensor  # int64 [K], segment before (-1: none counts)
    next: Tensor  # int64 [K], segment after (-1: none counts)

    @property
    def num(self) -> int:
        return int(self.start.shape[0])


def polyline_segments(polylines: list[np.ndarray]) -> Segments:
    """Segments of polylines (each float [n >= 2, 3]) with the official neighbour rules at the ends."""
    longest = max(p.shape[0] for p in polylines)
    starts, ends, prior, nxt = [], [], [], []
    base = 0
    for p in polylines:
        n = p.shape[0]
        gap = p[0].astype(np.float32) - p[-1].astype(np.float32)
        closed = bool(np.sum(np.square(gap), dtype=np.float32) < CYCLIC_TOLERANCE_M2) and n == longest
        k = np.arange(n - 1) + base
        before, after = k - 1, k + 1
        before[0] = k[-1] if closed else -1
        after[-1] = k[0] if closed else -1
        starts.append(p[:-1])
        ends.append(p[1:])
        prior.append(before)
        nxt.append(after)
        base += n - 1
    return Segments(torch.from_numpy(np.concatenate(starts).astype(np.float64)),
                    torch.from_numpy(np.concatenate(ends).astype(np.float64)),
                    torch.from_numpy(np.concatenate(prior)), torch.from_numpy(np.concatenate(nxt)))


def road_edge_segments(scene: Scene) -> Segments:
    """The scene's road-edge polylines of >= 2 points, in map order."""
    keep = np.flatnonzero(is_road_edge(scene.map_type) & (np.diff(scene.map_offsets) >= 2))
    return polyline_segments([scene.polyline(int(k)) for k in keep])


def _cross(a: Tensor, b: Tensor) -> Tensor:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _dot2(a: Tensor, b: Tensor) -> Tensor:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _rel_t(points: Tensor, start: Tensor, end: Tensor) -> Tensor:
    """Unclipped 2D projection parameter on each segment (0 for a degenerate one). [..., 3] -> [...]."""
    d = end - start
    den = _dot2(d, d)
    num = _dot2(points - start, d)
    return torch.where(den > 0, num / torch.where(den > 0, den, 1.0), 0.0)


def _offset(points: Tensor, start: Tensor, end: Tensor) -> tuple[Tensor, Tensor]:
    """Vector from the 2D-projected (clipped) point of each segment to the point, and the unclipped t."""
    t = _rel_t(points, start, end)
    return points - start - (end - start) * t.clamp(0.0, 1.0)[..., None], t


def _columns(start: Tensor, end: Tensor) -> list[Tensor]:
    """Per segment: start x, y, z, start-to-end x, y, z, 1 / its squared 2D length (0 if degenerate); [K] each."""
    d = end - start
    den = _dot2(d, d)
    inv = torch.where(den > 0, 1.0 / torch.where(den > 0, den, 1.0), 0.0)
    return [c.contiguous() for c in (*start.unbind(1), *d.unbind(1), inv)]


def stretched_key(start: Tensor, end: Tensor) -> Key:
    """Altitude-stretched 3D distance from points to the 2D-nearest point of segments (the official pairing)."""
    columns = _columns(start, end)

    def key(points: Tensor, seg: Tensor) -> Tensor:
        flat = seg.reshape(-1)
        sx, sy, sz, dx, dy, dz, inv = (c.index_select(0, flat).view(seg.shape) for c in columns)  # [Q, k]
        ox, oy, oz = points[:, 0:1] - sx, points[:, 1:2] - sy, points[:, 2:3] - sz
        t = ((ox * dx + oy * dy) * inv).clamp_(0.0, 1.0)
        ox, oy, oz = ox - dx * t, oy - dy * t, (oz - dz * t) * Z_STRETCH
        return (ox * ox + oy * oy + oz * oz).sqrt_()

    return key


def _side(points: Tensor, segments: Segments, seg: Tensor) -> Tensor:
    """+1 (right of the edge: off-road), -1 or 0 for each point w.r.t. its nearest segment ``seg`` [Q]."""
    s, e = segments.start[seg], segments.end[seg]
    d = e - s
    n = torch.sign(_cross(points - s, d))
    t = _rel_t(points, s, e)

    def neighbour(other: Tensor, before: bool) -> tuple[Tensor, Tensor]:
        has = other >= 0
        o = other.clamp_min(0)
        os, oe = segments.start[o], segments.end[o]
        n_other = torch.sign(_cross(points - os, oe - os))
        convex = _cross(oe - os, d) > 0 if before else _cross(d, oe - os) > 0
        return has, torch.where(convex, torch.maximum(n, n_other), torch.minimum(n, n_other))

    has_prior, sign_before = neighbour(segments.prior[seg], before=True)
    has_next, sign_after = neighbour(segments.next[seg], before=False)
    return torch.where((t < 0) & has_prior, sign_before, torch.where((t > 1) & has_next, sign_after, n))


def signed_distance_to_segments(points: Tensor, segments: Segments) -> Tensor:
    """Signed 2D distance of points [Q, 3] to the boundary the segments draw -> float64 [Q]."""
    stretch = (1.0, 1.0, Z_STRETCH)
    samples, owner, slack = segment_samples(segments.start.numpy(), segments.end.numpy(), SAMPLE_SPACING, stretch)
    index = SegmentIndex(samples, owner, slack, stretched_key(segments.start, segments.end))
    seg = index.nearest(points, scale=stretch)
    off, _ = _offset(points, segments.start[seg], segments.end[seg])
    return _side(points, segments, seg) * off[:, :2].norm(dim=-1)


def box_bottom_corners(x: Tensor, y: Tensor, z: Tensor, heading: Tensor, length: Tensor, width: Tensor,
                       height: Tensor) -> Tensor:
    """The 4 bottom corners of boxes, counter-clockwise from front-left. [...] each -> [..., 4, 3]."""
    c, s = torch.cos(heading), torch.sin(heading)
    a = torch.stack([length, -length, -length, length], dim=-1) / 2
    b = torch.stack([width, width, -width, -width], dim=-1) / 2
    cx = x[..., None] + c[..., None] * a - s[..., None] * b
    cy = y[..., None] + s[..., None] * a + c[..., None] * b
    cz = (z - height / 2)[..., None].expand_as(cx)
    return torch.stack([cx, cy, cz], dim=-1)


def distance_to_road_edge(x: Tensor, y: Tensor, z: Tensor, heading: Tensor, length: Tensor, width: Tensor,
                          height: Tensor, valid: Tensor, segments: Segments) -> Tensor:
    """Largest signed distance of a box's bottom corners to the road edge; -FAR where invalid.

    x, y, z, heading, valid [S, E, T]; length, width, height [E, T] -> float64 [S, E, T].
    """
    corners = box_bottom_corners(x, y, z, heading, *(t[None].expand_as(x) for t in (length, width, height)))
    points = corners[valid]  # [V, 4, 3]
    dist = signed_distance_to_segments(points.reshape(-1, 3), segments).view(-1, 4).amax(dim=1)  # [V]
    out = torch.full(x.shape, -FAR, dtype=torch.float64)
    out[valid] = dist
    return out
