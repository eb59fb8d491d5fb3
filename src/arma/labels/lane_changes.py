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
from arma.labels.lane_matching import LaneIndex, LaneMatch, lane_candidates
from arma.labels.meta_action import MetaAction
from arma.labels.runs import bridge, find_runs, paint, run_bounds

_LATERAL = (Relation.NEIGHBOUR, Relation.DIAGONAL, Relation.NONE)


def lateral_speed(match: LaneMatch, velocity: np.ndarray) -> np.ndarray:
    """Velocity [N, T, 2] across the bound lane, left positive (0 off lane). [N, T]."""
    c, s = np.cos(match.lane_heading), np.sin(match.lane_heading)
    return np.where(match.lane >= 0, c * velocity[..., 1] - s * velocity[..., 0], 0.0)


def _adjacent_lane_gap(index: LaneIndex, match: LaneMatch, kin: Kinematics, agent: np.ndarray, frame: np.ndarray,
                       side: np.ndarray, cfg: LabelConfig) -> np.ndarray:
    """Distance [m] from the bound lane's centreline to the nearest lane on ``side`` [S] (+1 left) of agent
    ``agent`` [S] at ``frame`` [S]: a lane within matching reach, running within ``lc_max_lane_angle_deg`` of
    the bound one and >= ``lc_min_lane_gap`` beside it; inf where there is none. Float64 [S]."""
    if agent.size == 0:
        return np.zeros(0)
    lane, _, lat, lane_heading = lane_candidates(index, kin.xy[agent, frame], kin.heading[agent, frame], cfg.matching)
    bound = match.lane[agent, frame][:, None]  # [S, 1]
    gap = side[:, None] * (match.offset[agent, frame][:, None] - lat)  # [S, C], centreline to centreline
    parallel = np.abs(wrap_angle(lane_heading - match.lane_heading[agent, frame][:, None])) <= \
        np.radians(cfg.lc_max_lane_angle_deg)
    ok = (lane >= 0) & (lane != bound) & (gap >= cfg.lc_min_lane_gap) & parallel
    return np.where(ok, gap, np.inf).min(axis=1)


def lane_change_labels(match: LaneMatch, index: LaneIndex, kin: Kinematics, valid: np.ndarray, dt: float,
                       cfg: LabelConfig) -> np.ndarray:
    """LEFT/RIGHT_LANE_CHANGE on maneuver frames, KEEP_LANE elsewhere. int8 [N, T]."""
    lane, offset = match.lane, match.offset  # [N, T]
    out = np.full(lane.shape, MetaAction.KEEP_LANE, np.int8)
    a, b = lane[:, :-1], lane[:, 1:]  # [N, T-1]
    switch = (a >= 0) & (b >= 0) & (a != b)
    agent, f = np.nonzero(switch)  # the new lane holds from frame f + 1
    f = f + 1
    rel = index.relation[lane[agent, f - 1], lane[agent, f]]
    gap = offset[agent, f - 1] - offset[agent, f]  # [S], left positive
    angle = np.abs(wrap_angle(match.lane_heading[agent, f] - match.lane_heading[agent, f - 1]))
    ok = np.isin(rel, _LATERAL) & (np.abs(gap) >= cfg.lc_min_lane_gap) & \
        (angle <= np.radians(cfg.lc_max_lane_angle_deg))
    agent, f, side = agent[ok], f[ok], np.sign(gap[ok]).astype(np.int64)

    v_lat = lateral_speed(match, kin.velocity)  # [N, T]
    slow = valid & ~kin.moving  # a stop pauses a maneuver without ending it
    seg_start, seg_end = run_bounds(valid)
    n, t = lane.shape
    frames = np.broadcast_to(np.arange(t), (n, t))
    # The maneuver is cut where the track ends, or where the agent stops and does not move again within it.
    last_move = np.max(np.where(kin.moving, frames, -1), axis=1)  # [N], the agent's last moving frame
    for s, code in ((1, MetaAction.LEFT_LANE_CHANGE), (-1, MetaAction.RIGHT_LANE_CHANGE)):
        towards = s * v_lat
        moving = (towards >= cfg.lc_lat_speed) | ((np.abs(offset) > cfg.eps_d) & (towards > 0))  # [N, T]
        moving = bridge(moving, slow) & valid
        run_start, run_end = run_bounds(moving)
        csum = np.concatenate([np.zeros((n, 1)), np.cumsum(towards, axis=1)], axis=1) * dt  # [N, T+1]
        pick = side == s
        ag, fr = agent[pick], f[pick]
        start = np.where(moving[ag, fr - 1], run_start[ag, fr - 1], fr - 1)
        end = np.where(moving[ag, fr], run_end[ag, fr], fr + 1)
        start = np.maximum(start, fr - cfg.lc_max_half_frames)
        end = np.minimum(end, np.minimum(fr + cfg.lc_max_half_frames, t))
        shift = csum[ag, end] - csum[ag, start]  # [S], lateral displacement towards the side
        cut = (start <= seg_start[ag, fr]) | (end >= seg_end[ag, fr]) | (end > last_move[ag])  # ends mid-maneuver
        keep = shift >= cfg.d_min * np.where(cut, cfg.lc_cut_shift_fraction, 1.0)
        out[paint(lane.shape, ag[keep], start[keep], end[keep])] = code

        # Without a switch of the bound lane: the window ends before the centre crosses, or the car stays
        # straddling the boundary; d_min of motion towards a lane beside the bound one is a lane change.
        runs = find_runs(moving)
        r_ag, r_start, r_end = runs.agent[runs.value], runs.start[runs.value], runs.end[runs.value]
        r_start = np.maximum(r_start, r_end - 2 * cfg.lc_max_half_frames)
        shift = s * offset[r_ag, r_end - 1] - np.maximum(s * offset[r_ag, r_start], 0.0)  # from the lane centre out
        cut = (r_start <= seg_start[r_ag, r_end - 1]) | (r_end >= seg_end[r_ag, r_end - 1]) | (r_end > last_move[r_ag])
        big = (shift >= cfg.d_min * np.where(cut, cfg.lc_cut_shift_fraction, 1.0)) & (lane[r_ag, r_end - 1] >= 0)
        r_ag, r_start, r_end, cut = r_ag[big], r_start[big], r_end[big], cut[big]
        gap = _adjacent_lane_gap(index, match, kin, r_ag, r_end - 1, np.full(r_ag.shape, s), cfg)  # [S']
        at_boundary = s * offset[r_ag, r_end - 1] >= np.minimum(cfg.d_min, gap / 2)  # |d_y| > d_min, or the edge
        keep = np.isfinite(gap) & (cut | at_boundary)
        out[paint(lane.shape, r_ag[keep], r_start[keep], r_end[keep])] = code
    return out


def lane_change_over_turn(lane_change: np.ndarray, turn: np.ndarray, match: LaneMatch, kin: Kinematics,
                          cfg: LabelConfig) -> np.ndarray:
    """Frames where a lane change outranks a turn (``lane_change``, ``turn`` int8 [N, T] from
    :func:`lane_change_labels` and :func:`arma.labels.turns.turn_labels`). The curvature of a lane change just
    before or after a turn merges into the turn's stretch; the turn is where the lane direction changes. So a
    lane-change run takes the first or last frames of a turn (not a U-turn) stretch where it is bound to a lane
    within ``lc_max_lane_angle_deg`` of the lanes at both its ends, when the rest of the stretch still turns the
    vehicle by >= ``theta_min_deg``; else the turn keeps them all. Bool [N, T]."""
    is_lc = (lane_change == MetaAction.LEFT_LANE_CHANGE) | (lane_change == MetaAction.RIGHT_LANE_CHANGE)
    in_turn = (turn == MetaAction.TURN_LEFT) | (turn == MetaAction.TURN_RIGHT)
    out = np.zeros(turn.shape, bool)
    if not (is_lc & in_turn).any():
        return out
    start, end = run_bounds(np.where(is_lc, lane_change, 0))  # [N, T], the lane-change run of each frame
    rows = np.arange(turn.shape[0])[:, None]
    heading, bound = match.lane_heading, match.lane >= 0
    limit = np.radians(cfg.lc_max_lane_angle_deg)
    parallel = (np.abs(wrap_angle(heading - heading[rows, start])) <= limit) & \
        (np.abs(wrap_angle(heading - heading[rows, end - 1])) <= limit)
    take = is_lc & in_turn & bound & bound[rows, start] & bound[rows, end - 1] & parallel  # [N, T]
    take_start, take_end = run_bounds(take)
    runs = find_runs(np.where(in_turn, turn, 0))
    turns = runs.value != 0
    agent, s, e = runs.agent[turns], runs.start[turns], runs.end[turns]  # [R], the turn stretches
    side = np.where(runs.value[turns] == MetaAction.TURN_LEFT, 1, -1)
    first = np.where(take[agent, s], np.minimum(take_end[agent, s], e), s)  # after the frames taken at the start
    last = np.where(take[agent, e - 1], np.maximum(take_start[agent, e - 1], s), e) - 1  # before those at the end
    turned = side * (kin.heading[agent, np.maximum(last, s)] - kin.heading[agent, np.minimum(first, e - 1)])
    keep = (first <= last) & (turned >= np.radians(cfg.theta_min_deg))  # the rest of the stretch still turns
    out[paint(out.shape, agent[keep], s[keep], first[keep])] = True
    out[paint(out.shape, agent[keep], last[keep] + 1, e[keep])] = True
    return out
