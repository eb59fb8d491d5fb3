"""Bind each agent frame to a lane: KD-tree candidates, then a Viterbi path along the lane graph.

Lane centerlines (junction lanes included) are resampled every ``spacing`` metres into a
cKDTree. A frame's candidates are the nearby lanes whose direction agrees with the agent's
heading, scored by squared distance and heading error ((2 sin(dtheta/2) / sigma)^2). A Viterbi pass per agent then
picks the lane sequence with the least emission plus transition cost, where transitions are
priced by the lanes' relation in the graph (stay < successor < neighbour < ... < jump), so an
agent stays on its lane, or moves to an exit / neighbour, rather than jumping between
overlapping lanes. Offsets follow the math convention: positive to the left of the lane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from arma.data.scene import HEADING, Scene, X, Y
from arma.labels.config import MatchingConfig
from arma.labels.lane_graph import Relation, lane_relations


@dataclass(frozen=True)
class LaneIndex:
    """Resampled lane centerlines of one scene and their relation table."""

    rows: np.ndarray  # int64 [L], map feature index of each lane
    samples: np.ndarray  # float64 [6, Q], x, y, unit direction tx, ty, cell extent lo (<= 0), hi (>= 0)
    heading: np.ndarray  # float64 [Q], lane direction at each sample
    lane: np.ndarray  # int64 [Q], lane (0..L-1) of each sample
    tree: cKDTree  # over (x, y, w cos(heading), w sin(heading)): nearest = cheapest
    relation: np.ndarray  # int8 [L+1, L+1], Relation; index L is "no lane"

    @property
    def num_lanes(self) -> int:
        return int(self.rows.shape[0])


@dataclass(frozen=True)
class LaneMatch:
    """The lane each agent frame is bound to and the Frenet offset to it."""

    lane: np.ndarray  # int64 [N, T], lane index 0..L-1 into LaneIndex.rows, -1 if none
    offset: np.ndarray  # float64 [N, T], signed lateral offset, left positive (0 if no lane)
    lane_heading: np.ndarray  # float64 [N, T], lane direction at the projection (0 if no lane)


def build_lane_index(scene: Scene, cfg: MatchingConfig) -> LaneIndex:
    """Resample the scene's lanes of types ``cfg.lane_types`` into a KD-tree."""
    rows = np.flatnonzero(np.isin(scene.map_type, cfg.lane_types) & (np.diff(scene.map_offsets) >= 2))
    starts, ends = scene.map_offsets[rows], scene.map_offsets[rows + 1]
    counts = ends - starts
    pidx = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))  # [P']
    pts = scene.map_points[pidx, :2].astype(np.float64)  # [P', 2]
    lane_of_pt = np.repeat(np.arange(rows.shape[0]), counts)
    seg = np.hypot(*(pts[1:] - pts[:-1]).T)
    seg[lane_of_pt[1:] != lane_of_pt[:-1]] = 0.0
    cum = np.concatenate([[0.0], np.cumsum(seg)])  # [P'], arc length, flat across lanes
    first = np.cumsum(counts) - counts  # [L], first point of each lane in pts
    last = first + counts - 1
    length = cum[last] - cum[first]  # [L]

    keep = length > 1e-3
    rows, first, last, length = rows[keep], first[keep], last[keep], length[keep]
    m = np.ceil(length / cfg.spacing).astype(np.int64) + 1  # [L], samples per lane
    lane = np.repeat(np.arange(rows.shape[0]), m)  # [Q]
    j = np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)  # [Q], sample index in its lane
    step = length / (m - 1)  # [L]
    key = cum[first[lane]] + j * step[lane]
    seg_i = np.clip(np.searchsorted(cum, key, side="right") - 1, first[lane], last[lane] - 1)  # [Q]
    d = pts[seg_i + 1] - pts[seg_i]
    d_len = np.hypot(d[:, 0], d[:, 1])
    frac = np.clip((key - cum[seg_i]) / np.maximum(d_len, 1e-9), 0.0, 1.0)
    points = pts[seg_i] + frac[:, None] * d
    ok = d_len > 1e-6
    half = 0.5 * step[lane]
    lo = np.where(j == 0, 0.0, -half)
    hi = np.where(j == m[lane] - 1, 0.0, half)
    tangent = d[ok] / d_len[ok, None]  # [Q, 2]
    return LaneIndex(
        rows=rows, samples=np.concatenate([points[ok].T, tangent.T, lo[None, ok], hi[None, ok]]),
        heading=np.arctan2(tangent[:, 1], tangent[:, 0]), lane=lane[ok],
        tree=cKDTree(np.concatenate([points[ok], _heading_weight(cfg) * tangent], 1)),
        relation=lane_relations(scene, rows),
    )


def _heading_weight(cfg: MatchingConfig) -> float:
    """Metres per unit of heading-vector difference in the KD-tree, so that its distance is the emission cost."""
    return cfg.sigma_d / np.radians(cfg.sigma_heading_deg)


def lane_candidates(index: LaneIndex, xy: np.ndarray, heading: np.ndarray, cfg: MatchingConfig
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Up to ``max_candidates`` lanes per query point, best first.

    ``xy`` [M, 2], ``heading`` [M]. Returns lane [M, C] (-1 where none), cost [M, C] (inf where
    none), signed lateral offset [M, C] and lane heading [M, C].
    """
    m = xy.shape[0]
    num = index.lane.shape[0]
    k = min(cfg.k, max(num, 1))
    w = _heading_weight(cfg)
    direction = np.stack([np.cos(heading), np.sin(heading)], 1)  # [M, 2]
    max_chord2 = 2.0 * (1.0 - np.cos(np.radians(cfg.max_heading_deg)))
    bound = np.sqrt((cfg.max_distance + cfg.spacing) ** 2 + w ** 2 * max_chord2)
    _, nn = index.tree.query(np.concatenate([xy, w * direction], 1), k=k, distance_upper_bound=bound)
    nn = nn.reshape(m, k)  # [M, k]
    found = nn < num
    nn = np.where(found, nn, 0)
    px, py, tx, ty, lo, hi = index.samples[:, nn]  # each [M, k]
    vx, vy = xy[:, 0, None] - px, xy[:, 1, None] - py
    lat = tx * vy - ty * vx
    lon = tx * vx + ty * vy
    excess = np.maximum(lon - hi, 0.0) + np.maximum(lo - lon, 0.0)
    dist2 = lat ** 2 + excess ** 2
    chord2 = 2.0 * (1.0 - tx * direction[:, 0, None] - ty * direction[:, 1, None])  # (2 sin(dtheta/2))^2
    ok = found & (dist2 <= cfg.max_distance ** 2) & (chord2 <= max_chord2)
    cost = np.where(ok, dist2 / cfg.sigma_d ** 2 + chord2 / np.radians(cfg.sigma_heading_deg) ** 2, np.inf)
    lane = np.where(ok, index.lane[nn], -1)

    # Keep each lane's cheapest sample: sort by (lane, cost), drop repeats, then sort by cost.
    bounded = np.minimum(cost, 1e6)
    order = np.argsort(lane + bounded / (1e6 + 1.0), axis=1)
    lane_s = np.take_along_axis(lane, order, 1)
    repeat = np.zeros_like(ok)
    repeat[:, 1:] = lane_s[:, 1:] == lane_s[:, :-1]
    cost_s = np.where(repeat | (lane_s < 0), np.inf, np.take_along_axis(cost, order, 1))
    c = min(cfg.max_candidates, k)
    best = np.argsort(cost_s, axis=1)[:, :c]  # [M, C]
    pick = np.take_along_axis(order, best, 1)
    cost_c = np.take_along_axis(cost_s, best, 1)
    none = ~np.isfinite(cost_c)
    return (np.where(none, -1, np.take_along_axis(lane, pick, 1)), cost_c,
            np.take_along_axis(lat, pick, 1), index.heading[np.take_along_axis(nn, pick, 1)])


def _transition_costs(cfg: MatchingConfig) -> np.ndarray:
    """Cost per :class:`Relation` code, float64 [9]."""
    table = np.zeros(len(Relation))
    table[Relation.SUCCESSOR] = cfg.cost_successor
    table[Relation.NEIGHBOUR] = cfg.cost_neighbour
    table[Relation.SUCCESSOR2] = cfg.cost_successor2
    table[Relation.DIAGONAL] = cfg.cost_diagonal
    table[Relation.SIBLING] = cfg.cost_sibling
    table[Relation.PREDECESSOR] = cfg.cost_predecessor
    table[Relation.NONE] = cfg.cost_jump
    table[Relation.OFF_LANE] = cfg.off_lane_switch_cost
    return table


def _viterbi(state_lane: np.ndarray, emission: np.ndarray, relation: np.ndarray, costs: np.ndarray
             ) -> np.ndarray:
    """Cheapest state sequence; ``state_lane`` int64 [N, T, S] (lane index, L for "no lane"),
    ``emission`` [N, T, S]. Returns the chosen state per frame, int64 [N, T]."""
    n, t, s = emission.shape
    lanes = state_lane.transpose(1, 0, 2)  # [T, N, S]
    emit = np.ascontiguousarray(emission.transpose(1, 0, 2))  # [T, N, S]
    trans = costs[relation[lanes[1:, :, :, None], lanes[:-1, :, None, :]]]  # [T-1, N, S_cur, S_prev]
    back = np.zeros((t, n, s), np.intp)
    acc = emit[0]  # [N, S]
    for f in range(1, t):
        total = trans[f - 1] + acc[:, None, :]  # [N, S_cur, S_prev]
        back[f] = total.argmin(axis=2)
        acc = np.take_along_axis(total, back[f][..., None], 2)[..., 0] + emit[f]
    path = np.zeros((t, n), np.intp)
    path[-1] = np.argmin(acc, axis=1)
    rows = np.arange(n)
    for f in range(t - 1, 0, -1):
        path[f - 1] = back[f, rows, path[f]]
    return path.T


def match_lanes(index: LaneIndex, state: np.ndarray, valid: np.ndarray, cfg: MatchingConfig) -> LaneMatch:
    """Lane binding of agents ``state`` [N, T, 9] on the frames ``valid`` [N, T]."""
    n, t = valid.shape
    c = min(cfg.max_candidates, cfg.k)
    lane = np.full((n, t, c), -1, np.int64)  # [N, T, C]
    cost = np.full((n, t, c), np.inf)
    lat = np.zeros((n, t, c))
    lane_heading = np.zeros((n, t, c))
    if index.num_lanes and valid.any():
        xy = state[valid][:, [X, Y]].astype(np.float64)  # [M, 2]
        found = lane_candidates(index, xy, state[valid][:, HEADING].astype(np.float64), cfg)
        lane[valid], cost[valid], lat[valid], lane_heading[valid] = found
    num = index.num_lanes
    state_lane = np.concatenate([np.where(lane >= 0, lane, num), np.full((n, t, 1), num)], axis=2)  # [N, T, S]
    off_lane = np.where(valid, cfg.off_lane_cost, 0.0)[..., None]
    emission = np.concatenate([np.where(valid[..., None], cost, np.inf), off_lane], axis=2)
    path = _viterbi(state_lane, emission, index.relation, _transition_costs(cfg))  # [N, T]
    on_lane = path < c
    pick = np.minimum(path, c - 1)[..., None]
    chosen = np.where(on_lane, np.take_along_axis(lane, pick, 2)[..., 0], -1)
    return LaneMatch(
        lane=chosen,
        offset=np.where(on_lane, np.take_along_axis(lat, pick, 2)[..., 0], 0.0),
        lane_heading=np.where(on_lane, np.take_along_axis(lane_heading, pick, 2)[..., 0], 0.0),
    )
