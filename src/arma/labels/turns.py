"""Turns and U-turns: runs of unidirectional curvature with enough heading change (paper App. C).

A frame is curved when the agent moves at a trusted speed and |kappa| >= eps_kappa (else it is
straight, the paper's keep-lane curvature). A run of one sign is a turn when its heading change
is >= theta_min and its peak |kappa| >= kappa_min, a U-turn when the heading change is within
alpha of 180 deg and the peak exceeds kappa_max (a sharper run without a U-turn's heading change
stays a turn). Slow frames, and straight or opposite-sign stretches of at most
``turn_gap_frames`` frames, inside a run of one curvature sign neither end nor break it (a left
turn with a stop for oncoming traffic stays one turn; a one-frame curvature glitch in a tight
U-turn does not split it).

The heading change is measured over the whole run, not over W_t (a 1 s window can never hold a
U-turn's 180 deg). When the agent is bound to lanes at both ends of the run and those run
within theta_min of each other, the lane direction change is used instead: a turn changes the lane direction, while the
yaw back to the lane direction at the end of a slow lane change does not.
Sign convention: counter-clockwise (left) is positive. The paper's text states the opposite
sign for turns (kappa < 0 = left turn), a frame with y pointing the other way; the classes are
the same.
"""

from __future__ import annotations

import numpy as np

from arma.labels.config import LabelConfig
from arma.labels.features import Kinematics, wrap_angle
from arma.labels.lane_matching import LaneMatch
from arma.labels.meta_action import MetaAction
from arma.labels.runs import find_runs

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


def turn_labels(kin: Kinematics, valid: np.ndarray, match: LaneMatch, cfg: LabelConfig) -> np.ndarray:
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

    runs = find_runs(sign)
    turn = (runs.value == 1) | (runs.value == -1)
    agent, start, end, side = runs.agent[turn], runs.start[turn], runs.end[turn], runs.value[turn]
    first, last = start, end - 1
    theta_min, alpha = np.radians(cfg.theta_min_deg), np.radians(cfg.alpha_deg)
    dtheta = kin.heading[agent, last] - kin.heading[agent, first]  # [R]
    bound = (match.lane[agent, first] >= 0) & (match.lane[agent, last] >= 0)
    lane_dtheta = wrap_angle(match.lane_heading[agent, last] - match.lane_heading[agent, first])
    dtheta = side * np.where(bound & (np.abs(lane_dtheta) < theta_min), lane_dtheta, dtheta)  # along kappa
    peak_all = np.maximum.reduceat(np.abs(kappa).reshape(-1), runs.agent * sign.shape[1] + runs.start)  # [R]
    peak = peak_all[turn]
    is_uturn = (np.abs(dtheta - np.pi) <= alpha) & (peak > cfg.kappa_max)
    is_turn = (dtheta >= theta_min) & (peak >= cfg.kappa_min)
    left = side > 0
    code = np.where(is_uturn, np.where(left, MetaAction.LEFT_U_TURN, MetaAction.RIGHT_U_TURN),
                    np.where(left, MetaAction.TURN_LEFT, MetaAction.TURN_RIGHT))
    code = np.where(is_turn | is_uturn, code, MetaAction.KEEP_LANE)

    out_code = np.full(runs.value.shape, MetaAction.KEEP_LANE, np.int8)
    out_code[np.flatnonzero(turn)] = code
    return np.repeat(out_code, runs.length).reshape(sign.shape)
