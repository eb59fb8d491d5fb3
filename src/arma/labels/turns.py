"""Turns and U-turns: stretches of one curvature sign judged by the heading change they show (paper App. C).

A frame is curved when the agent moves at a trusted speed and |kappa| >= eps_kappa (else it is
straight, the paper's keep-lane curvature). Slow frames, and straight or opposite-sign stretches of at most
``turn_gap_frames`` frames, inside a run of one curvature sign neither end nor break it (a left turn with a
stop for oncoming traffic stays one turn; a one-frame curvature glitch in a tight U-turn does not split it).
Runs of one sign separated only by a straight piece of at most ``turn_merge_gap_m`` metres travelled are one
curved stretch (junction lanes are often two arcs with a straight between them: an 18 deg and a 14 deg arc
make one 32 deg stretch, not two runs under ``theta_min``).

A stretch is judged by the heading change visible in the track over it and the frames just before and after
it that neither move straight nor curve the other way (slow frames, arcs of its side too short to count: a car
creeping out of a turnaround has turned on the spot); the vehicle's heading, unwrapped (a 1 s window W_t can
never hold a U-turn's 180 deg):
- a turn when it is >= theta_min and the peak |kappa| >= kappa_min; the side is the curvature sign. A partial
  turn (SUMO's 30-75 deg 'L' / 'R' connections) is a turn exactly when it shows >= theta_min: no threshold
  reproduces SUMO's own codes, which call 28-44 deg connections straight or partial alike.
- a U-turn when the peak |kappa| exceeds kappa_max and the path reverses: the heading change is within
  ``alpha_deg`` of 180 deg, or the stretch is cut by the track's start or end after >= ``uturn_cut_min_deg``
  and a lane runs within ``uturn_lane_alpha_deg`` of the reverse of the heading at its uncut end where a U-turn
  of the radius seen would land (two radii beside that end, toward the turn): the car heads back toward the lane
  of opposite direction. A stretch whose two ends are bound to lanes
  away from the track's ends is a U-turn only when those lanes are within ``uturn_lane_alpha_deg`` of
  opposite (a 150 deg left turn into an acute junction is no U-turn).
- when both ends are bound to lanes, inside the track, that run within theta_min of each other, the stretch
  is no turn: a turn changes the lane direction, the yaw back to the lane at the end of a slow lane change
  does not. At the track's ends the lane direction is not used (the lane seen there lags the visible turn).
Sign convention: counter-clockwise (left) is positive. The paper's text states the opposite
sign for turns (kappa < 0 = left turn), a frame with y pointing the other way; the classes are
the same.
"""

from __future__ import annotations

import numpy as np

from arma.labels.config import LabelConfig
from arma.labels.features import Kinematics, wrap_angle
from arma.labels.lane_matching import LaneIndex, LaneMatch, lane_candidates
from arma.labels.meta_action import MetaAction
from arma.labels.runs import find_runs, run_bounds

_TRANSPARENT = 2  # slow frame or short straight gap: takes the sign of the run around it


def _fill_transparent(sign: np.ndarray) -> np.ndarray:
    """Give transparent frames the curvature sign when the runs before and after agree. [N, T]."""
    n, t = sign.shape
    solid = sign != _TRANSPARENT
    frames = np.broadcast_to(np.arange(t), (n, t))
    rows = np.arange(n)[:, None]
    before = np.maximum.accumulate(np.where(solid, frames, -1), axis=1)  # [N, T], last solid frame
    after = np.minimum.accumulate(np.where(solid, frames, t)[:, ::-1], axis=1)[:, ::-1]  # next solid
    prev_sign = np.where(before >= 0, sign[rows, np.maximum(before, 0)], 0)
    next_sign = np.where(after < t, sign[rows, np.minimum(after, t - 1)], 0)
    filled = np.where(prev_sign == next_sign, prev_sign, 0)
    return np.where(solid, sign, filled)


def _merge_short_straights(sign: np.ndarray, path: np.ndarray, max_gap_m: float) -> np.ndarray:
    """Straight runs (0) between two runs of one curvature sign take that sign when the agent travels at most
    ``max_gap_m`` over them (``path`` [N, T], m). [N, T]."""
    runs = find_runs(sign)
    r = runs.value.shape[0]
    if r < 3:
        return sign
    prev, nxt = np.arange(r) - 1, np.arange(r) + 1
    prev[0], nxt[-1] = 0, r - 1
    same_agent = (runs.agent[prev] == runs.agent) & (runs.agent[nxt] == runs.agent) & (prev != np.arange(r)) & \
        (nxt != np.arange(r))
    side = runs.value[prev]
    gap = path[runs.agent, runs.end - 1] - path[runs.agent, np.maximum(runs.start - 1, 0)]  # [R], m
    merge = (runs.value == 0) & same_agent & (np.abs(side) == 1) & (runs.value[nxt] == side) & (gap <= max_gap_m)
    value = np.where(merge, side, runs.value).astype(sign.dtype)
    return np.repeat(value, runs.length).reshape(sign.shape)


def _reverse_lane_near(index: LaneIndex, xy: np.ndarray, heading: np.ndarray, cfg: LabelConfig) -> np.ndarray:
    """Whether a lane within matching reach of ``xy`` [R, 2] runs within ``uturn_lane_alpha_deg`` of ``heading``
    [R]. Bool [R]."""
    if xy.shape[0] == 0 or index.num_lanes == 0:
        return np.zeros(xy.shape[0], bool)
    lane, _, _, lane_heading = lane_candidates(index, xy, heading, cfg.matching)  # [R, C]
    close = np.abs(wrap_angle(lane_heading - heading[:, None])) <= np.radians(cfg.uturn_lane_alpha_deg)
    return ((lane >= 0) & close).any(axis=1)


def turn_labels(kin: Kinematics, valid: np.ndarray, match: LaneMatch, index: LaneIndex,
                cfg: LabelConfig) -> np.ndarray:
    """TURN_* / *_U_TURN on turn frames, KEEP_LANE elsewhere. int8 [N, T]."""
    kappa = kin.curvature  # [N, T]
    curved = kin.moving & (np.abs(kappa) >= cfg.eps_kappa)
    straight = kin.moving & ~curved
    sign = np.where(curved, np.sign(kappa), np.where(straight, 0, _TRANSPARENT)).astype(np.int8)
    sign[~valid] = 3  # invalid frames break every run
    gaps = find_runs(sign)
    short_gap = (np.abs(gaps.value) <= 1) & (gaps.length <= cfg.turn_gap_frames)  # straight or a sign glitch
    sign = np.repeat(np.where(short_gap, _TRANSPARENT, gaps.value), gaps.length).reshape(sign.shape)
    sign = _fill_transparent(sign)
    sign = _merge_short_straights(sign, kin.path, cfg.turn_merge_gap_m)

    runs = find_runs(sign)
    turn = (runs.value == 1) | (runs.value == -1)
    agent, start, end, side = runs.agent[turn], runs.start[turn], runs.end[turn], runs.value[turn]
    # The heading change counts from the last frame before the stretch that moves straight or curves the other way
    # (the agent turns on the spot while creeping, and a short arc cut off by a crawl still turned it).
    before, after = np.maximum(start - 1, 0), np.minimum(end, sign.shape[1] - 1)
    first, last = start.copy(), end - 1
    for s in (1, -1):
        lead = valid & (~kin.moving | (curved & (np.sign(kappa) == s)))  # [N, T]
        lead_start, lead_end = run_bounds(lead)
        k = side == s
        first[k] = np.where((start[k] > 0) & lead[agent[k], before[k]], lead_start[agent[k], before[k]], start[k])
        last[k] = np.where((end[k] < sign.shape[1]) & lead[agent[k], after[k]], lead_end[agent[k], after[k]] - 1,
                           end[k] - 1)
    seg_start, seg_end = run_bounds(valid)
    touches = (first <= seg_start[agent, first]) | (last + 1 >= seg_end[agent, first])  # slow ends included
    cut_start = start <= seg_start[agent, first]  # the track starts / ends while the agent still turns
    cut_end = end >= seg_end[agent, first]
    theta_min, alpha = np.radians(cfg.theta_min_deg), np.radians(cfg.alpha_deg)
    lane_alpha = np.radians(cfg.uturn_lane_alpha_deg)
    dtheta = side * (kin.heading[agent, last] - kin.heading[agent, first])  # [R], visible, along kappa
    bound = (match.lane[agent, first] >= 0) & (match.lane[agent, last] >= 0) & ~touches
    lane_dtheta = np.abs(wrap_angle(match.lane_heading[agent, last] - match.lane_heading[agent, first]))  # [0, pi]
    peak_all = np.maximum.reduceat(np.abs(kappa).reshape(-1), runs.agent * sign.shape[1] + runs.start)  # [R]
    peak = peak_all[turn]

    tight = peak > cfg.kappa_max
    reversed_lanes = lane_dtheta >= np.pi - lane_alpha
    is_uturn = tight & np.where(bound, reversed_lanes & (dtheta >= np.radians(cfg.uturn_cut_min_deg)),
                                np.abs(dtheta - np.pi) <= alpha)
    cut = (cut_start ^ cut_end) & tight & ~is_uturn & (dtheta >= np.radians(cfg.uturn_cut_min_deg))
    if cut.any():  # is the lane of opposite direction where a U-turn of the radius seen would land?
        k = np.flatnonzero(cut)
        other = np.where(cut_end[k], first[k], last[k])  # the uncut end
        radius = (kin.path[agent[k], last[k]] - kin.path[agent[k], first[k]]) / dtheta[k]  # [K], m
        h = kin.heading[agent[k], other]
        normal = side[k, None] * np.stack([-np.sin(h), np.cos(h)], axis=1)  # [K, 2], towards the turn
        landing = kin.xy[agent[k], other] + 2.0 * radius[:, None] * normal
        is_uturn[k] = _reverse_lane_near(index, landing, h + np.pi, cfg)
    lane_says_straight = bound & (lane_dtheta < theta_min)
    is_turn = (dtheta >= theta_min) & (peak >= cfg.kappa_min) & ~lane_says_straight
    left = side > 0
    code = np.where(is_uturn, np.where(left, MetaAction.LEFT_U_TURN, MetaAction.RIGHT_U_TURN),
                    np.where(left, MetaAction.TURN_LEFT, MetaAction.TURN_RIGHT))
    code = np.where(is_turn | is_uturn, code, MetaAction.KEEP_LANE)

    out_code = np.full(runs.value.shape, MetaAction.KEEP_LANE, np.int8)
    out_code[np.flatnonzero(turn)] = code
    return np.repeat(out_code, runs.length).reshape(sign.shape)
