"""Red-light violations: an object crosses the stop point of a red signal on the lane it is on.

The lane an object is on is the surface-street lane with the nearest segment. Each signal's
stop point is projected on the nearest segment of its own lane; a crossing is a step whose
projection (on that segment's line) passes the stop point's, the lane at the new step being the
signal's and the signal red (STOP or ARROW_STOP) at that step.

With ``official=True`` the nearest-segment search reproduces the official code: the "distance"
is ``|start_to_point + start_to_end * t|`` (added where it should be subtracted, so it is the
distance to the start point pushed away along the segment), and every lane except the longest
has one more "segment" from its last point to the origin (its zero padding). Near a lane's
start the wrong lane often wins, so a crossing there is missed; a stop point on a lane's last
point picks the padding segment, whose direction points back to the origin, so crossings there
are missed too. ``official=False`` uses true point-to-segment distances over real segments.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from arma.data.codes import MapType, SignalState
from arma.data.scene import Scene
from arma.metrics.realism.spatial import SegmentIndex, segment_samples

_STOP_STATES = (int(SignalState.ARROW_STOP), int(SignalState.STOP))
SAMPLE_SPACING = 1.0  # m between the k-d tree samples of a segment


@dataclass
class LaneSegments:
    """Segments of the surface-street lanes (2D), in the official order, with the lane of each."""

    start: Tensor  # float64 [K, 2]
    end: Tensor  # float64 [K, 2]
    lane: Tensor  # int64 [K], row in lane_id
    lane_id: np.ndarray  # int64 [L]


@dataclass
class Signals:
    """Per-lane signals: one column per distinct signal lane (the last one wins, as in the official)."""

    lane_id: Tensor  # int64 [G]
    is_stop: Tensor  # bool [T, G]
    stop_point: Tensor  # float64 [G, 2]


def lane_segments(scene: Scene, official: bool) -> LaneSegments | None:
    """Segments of the surface-street lanes of >= 2 points (None when there is none)."""
    keep = np.flatnonzero((scene.map_type == int(MapType.LANE_SURFACE_STREET)) & (np.diff(scene.map_offsets) >= 2))
    if keep.size == 0:
        return None
    return polyline_lanes([scene.polyline(int(k))[:, :2].astype(np.float64) for k in keep], scene.map_id[keep],
                          official)


def polyline_lanes(lines: list[np.ndarray], lane_id: np.ndarray, official: bool) -> LaneSegments:
    """Segments of lane polylines (each [n >= 2, 2]); official: plus each shorter lane's padding segment."""
    longest = max(p.shape[0] for p in lines)
    starts, ends, lanes = [], [], []
    for row, p in enumerate(lines):
        start, end = p[:-1], p[1:]
        if official and p.shape[0] < longest:  # the step from the last point to the zero padding
            start, end = p, np.concatenate([p[1:], np.zeros((1, 2))])
        starts.append(start)
        ends.append(end)
        lanes.append(np.full(start.shape[0], row))
    return LaneSegments(torch.from_numpy(np.concatenate(starts)), torch.from_numpy(np.concatenate(ends)),
                        torch.from_numpy(np.concatenate(lanes)), lane_id)


def signals(scene: Scene) -> Signals:
    """The scene's signals, one column per distinct lane."""
    ids = scene.signal_lane_id
    last = {int(lane): col for col, lane in enumerate(ids.tolist())}
    cols = np.asarray(list(last.values()), np.int64)
    state = scene.signal_state[:, cols]  # [T, G]
    return Signals(torch.from_numpy(ids[cols]), torch.from_numpy(np.isin(state, _STOP_STATES)),
                   torch.from_numpy(scene.signal_stop_point[cols, :2].astype(np.float64)))


def _rel_t(points: Tensor, start: Tensor, end: Tensor) -> Tensor:
    d = end - start
    den = (d * d).sum(-1)
    num = ((points - start) * d).sum(-1)
    return torch.where(den > 0, num / torch.where(den > 0, den, 1.0), 0.0)


def _key(official: bool, start: Tensor, end: Tensor) -> Callable[[Tensor, Tensor], Tensor]:
    """(Official: mis-signed) distance of points [Q, 2+] to segments [Q, k] -> [Q, k]."""
    d = end - start
    den = (d * d).sum(-1)
    inv = torch.where(den > 0, 1.0 / torch.where(den > 0, den, 1.0), 0.0)
    columns = [c.contiguous() for c in (*start.unbind(1), *d.unbind(1), inv)]
    sign = 1.0 if official else -1.0

    def key(points: Tensor, seg: Tensor) -> Tensor:
        flat = seg.reshape(-1)
        sx, sy, dx, dy, inv_den = (c.index_select(0, flat).view(seg.shape) for c in columns)  # [Q, k]
        ox, oy = points[:, 0:1] - sx, points[:, 1:2] - sy
        t = ((ox * dx + oy * dy) * inv_den).clamp_(0.0, 1.0) * sign
        ox, oy = ox + dx * t, oy + dy * t
        return (ox * ox + oy * oy).sqrt_()
    return key


def nearest_lane(xy: Tensor, lanes: LaneSegments, official: bool) -> Tensor:
    """Row (in lanes.lane_id) of the lane nearest each point. xy [Q, 2] -> int64 [Q].

    The official distance is never below the distance to the segment's start, so the starts
    alone index it; true distances are indexed by samples along the segments.
    """
    start, end = lanes.start.numpy(), lanes.end.numpy()
    if official:
        samples, owner, slack = start, np.arange(start.shape[0]), 0.0
    else:
        samples, owner, slack = segment_samples(start, end, SAMPLE_SPACING)
    index = SegmentIndex(samples, owner, slack, _key(official, lanes.start, lanes.end))
    return lanes.lane[index.nearest(torch.cat([xy, torch.zeros_like(xy[:, :1])], dim=1))]


def _stop_segments(sig: Signals, lanes: LaneSegments, official: bool) -> tuple[Tensor, Tensor, Tensor]:
    """Per signal: whether its lane is a scored lane, and the (start, end) of its stop point's segment [G, 2]."""
    row_of = {int(i): r for r, i in enumerate(lanes.lane_id.tolist())}
    rows = torch.tensor([row_of.get(int(i), -1) for i in sig.lane_id.tolist()], dtype=torch.int64)
    has_lane = rows >= 0
    start = torch.zeros(rows.shape[0], 2, dtype=torch.float64)
    end = torch.zeros_like(start)
    key = _key(official, lanes.start, lanes.end)
    for g in torch.nonzero(has_lane).flatten().tolist():
        seg = torch.nonzero(lanes.lane == rows[g]).flatten()  # ascending
        best = seg[key(sig.stop_point[g][None], seg[None])[0].argmin()]
        start[g], end[g] = lanes.start[best], lanes.end[best]
    return has_lane, start, end


def red_light_violation(x: Tensor, y: Tensor, valid: Tensor, scene: Scene, official: bool = True) -> Tensor:
    """Whether each object crosses a red light's stop point at each step after the first.

    x, y [S, E, T+1] from the step before the first wanted one; valid [S, E, T] -> bool [S, E, T].
    """
    out = torch.zeros(valid.shape, dtype=torch.bool)
    lanes = lane_segments(scene, official)
    sig = signals(scene)
    if lanes is None or sig.lane_id.shape[0] == 0:
        return out
    has_lane, start, end = _stop_segments(sig, lanes, official)
    xy = torch.stack([x, y], dim=-1)  # [S, E, T+1, 2]
    stop_t = _rel_t(sig.stop_point, start, end)  # [G]
    rel_t = _rel_t(xy[..., None, :], start, end)  # [S, E, T+1, G]
    crossed = (rel_t[:, :, :-1] < stop_t) & (rel_t[:, :, 1:] > stop_t)  # [S, E, T, G]
    steps = scene.num_steps - valid.shape[-1]  # first wanted step
    red = sig.is_stop[steps:] & has_lane  # [T, G]
    candidate = valid[..., None] & crossed & red  # [S, E, T, G]
    check = candidate.any(dim=-1)
    if not bool(check.any()):
        return out
    lane_rows = torch.full(valid.shape, -1, dtype=torch.int64)
    lane_rows[check] = nearest_lane(xy[:, :, 1:][check], lanes, official)
    lane_ids = torch.from_numpy(lanes.lane_id)[lane_rows.clamp_min(0)]  # [S, E, T]
    return (candidate & (lane_ids[..., None] == sig.lane_id)).any(dim=-1) & check
