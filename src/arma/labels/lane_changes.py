"""Lane changes: a switch of the bound lane to a lateral neighbour, labeled over the whole maneuver.

A switch between consecutive frames counts when the two lanes are side by side (graph relation
neighbour, a neighbour's exit, or unrelated, never successor / fork / merge), run within
``lc_max_lane_angle_deg`` of each other and lie ``lc_min_lane_gap`` apart across the agent
(offset to the old lane minus offset to the new one; its sign is the side, left positive). The
maneuver spans the frames around the switch where the agent moves towards that side (lateral
speed w.r.t. the bound lane >= ``lc_lat_speed``, or any speed that way while still more than
``eps_d`` from a lane centre; slow frames in between pause it), at most ``lc_max_half_frames``
each way, and must displace the agent laterally by >= ``d_min`` (by ``lc_cut_shift_fraction``
of it when the track starts or ends mid-maneuver).
"""

from __future__ import annotations

import numpy as np

from arma.labels.config import LabelConfig
from arma.labels.features import Kinematics, wrap_angle
from arma.labels.lane_graph import Relation
from arma.labels.lane_matching import LaneMatch
from arma.labels.meta_action import MetaAction
from arma.labels.runs import bridge, paint, run_bounds

_LATERAL = (Relation.NEIGHBOUR, Relation.DIAGONAL, Relation.NONE)


def lateral_speed(match: LaneMatch, velocity: np.ndarray) -> np.ndarray:
    """Velocity [N, T, 2] across the bound lane, left positive (0 off lane). [N, T]."""
    c, s = np.cos(match.lane_heading), np.sin(match.lane_heading)
    return np.where(match.lane >= 0, c * velocity[..., 1] - s * velocity[..., 0], 0.0)


def lane_change_labels(match: LaneMatch, relation: np.ndarray, kin: Kinematics, valid: np.ndarray, dt: float,
                       cfg: LabelConfig) -> np.ndarray:
    """LEFT/RIGHT_LANE_CHANGE on maneuver frames, KEEP_LANE elsewhere. int8 [N, T]."""
    lane, offset = match.lane, match.offset  # [N, T]
    out = np.full(lane.shape, MetaAction.KEEP_LANE, np.int8)
    a, b = lane[:, :-1], lane[:, 1:]  # [N, T-1]
    switch = (a >= 0) & (b >= 0) & (a != b)
    agent, f = np.nonzero(switch)  # the new lane holds from frame f + 1
    f = f + 1
    rel = relation[lane[agent, f - 1], lane[agent, f]]
    gap = offset[agent, f - 1] - offset[agent, f]  # [S], left positive
    angle = np.abs(wrap_angle(match.lane_heading[agent, f] - match.lane_heading[agent, f - 1]))
    ok = np.isin(rel, _LATERAL) & (np.abs(gap) >= cfg.lc_min_lane_gap) & \
        (angle <= np.radians(cfg.lc_max_lane_angle_deg))
    agent, f, side = agent[ok], f[ok], np.sign(gap[ok]).astype(np.int64)
    if agent.size == 0:
        return out

    v_lat = lateral_speed(match, kin.velocity)  # [N, T]
    slow = valid & ~kin.moving  # a stop pauses a maneuver without ending it
    seg_start, seg_end = run_bounds(valid)
    t = lane.shape[1]
    for s, code in ((1, MetaAction.LEFT_LANE_CHANGE), (-1, MetaAction.RIGHT_LANE_CHANGE)):
        pick = side == s
        if not pick.any():
            continue
        towards = s * v_lat
        moving = (towards >= cfg.lc_lat_speed) | ((np.abs(offset) > cfg.eps_d) & (towards > 0))  # [N, T]
        moving = bridge(moving, slow)
        run_start, run_end = run_bounds(moving)
        ag, fr = agent[pick], f[pick]
        start = np.where(moving[ag, fr - 1], run_start[ag, fr - 1], fr - 1)
        end = np.where(moving[ag, fr], run_end[ag, fr], fr + 1)
        start = np.maximum(start, fr - cfg.lc_max_half_frames)
        end = np.minimum(end, np.minimum(fr + cfg.lc_max_half_frames, t))
        csum = np.concatenate([np.zeros((lane.shape[0], 1)), np.cumsum(towards, axis=1)], axis=1) * dt
        shift = csum[ag, end] - csum[ag, start]  # [S], lateral displacement towards the side
        cut = (start <= seg_start[ag, fr]) | (end >= seg_end[ag, fr])  # the track starts / ends mid-maneuver
        keep = shift >= cfg.d_min * np.where(cut, cfg.lc_cut_shift_fraction, 1.0)
        out[paint(lane.shape, ag[keep], start[keep], end[keep])] = code
    return out
