"""The onset rule of the decision list (v2): a lane-change or turn target counts only when its maneuver starts after
the current frame, so that the ego's momentum does not already carry it out.

Per ego, a maneuver target is kept when
- neither the labeler nor the simulator's ground truth shows the maneuver at any frame up to ``onset_margin_s``
  after the current one (labels [N, T] of the log; ``sumo_lc_maneuver`` of that side for a lane change, a junction
  connection of that direction in ``sumo_conn_dir`` for a turn), and
- at the current frame the ego is bound to a lane (the labeler's own lane matching) with a lateral offset within
  ``max_lane_offset_m`` of its centerline and a heading within ``max_lane_heading_deg`` of the lane's direction:
  it drives along its lane, not already across it or into a curve, and
- neither momentum extrapolation of the ego from the current frame (constant velocity; constant speed and yaw rate,
  :mod:`arma.kinematics.extrapolate`) performs the target by the benchmark's own judge: over 8 s a straight line
  leaves its lane from a heading error of a degree or two, or on a curved road, and the labeler then sees the lane
  change that no one asked for. The margins alone do not rule that out (README, Evaluation).
Keep-lane targets are not filtered: keeping a curved lane is what keep lane must handle. A counterfactual target
(:mod:`arma.evaluation.counterfactuals`) is refused on the same momentum test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from arma.data.scene import HEADING, VX, VY, Scene, X, Y
from arma.evaluation.judge import ego_samples_scene
from arma.kinematics.extrapolate import constant_turn_rate, momentum_yaw_rate
from arma.labels import label_meta_actions
from arma.labels.config import LabelConfig
from arma.labels.features import wrap_angle
from arma.labels.lane_matching import build_lane_index, match_lanes
from arma.labels.meta_action import MetaAction
from arma.metrics.decision import performs

LEFT_CONN, RIGHT_CONN, STRAIGHT_CONN = {2, 5}, {3, 6}, {0, 1}  # sumo_conn_dir codes (map_build.CONN_DIR_CODES)
LANE_CHANGE_SIDE = {int(MetaAction.LEFT_LANE_CHANGE): 1, int(MetaAction.RIGHT_LANE_CHANGE): -1}
TURN_CONNECTIONS = {int(MetaAction.TURN_LEFT): LEFT_CONN, int(MetaAction.TURN_RIGHT): RIGHT_CONN}


@dataclass(frozen=True)
class OnsetRule:
    """The onset filter's bounds (``eval.onset_margin_s`` etc. of ``eval=decision_list``)."""

    onset_margin_s: float = 0.5
    max_lane_offset_m: float = 0.5
    max_lane_heading_deg: float = 5.0

    def margin_frames(self, dt: float) -> int:
        return int(round(self.onset_margin_s / dt))


def first_frame(mask: np.ndarray) -> int | None:
    """The first True index of a bool [T] row, or None."""
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def maneuver_onset(scene: Scene, labels: np.ndarray, target: int) -> int | None:
    """The first frame at which the labeler (labels [N, T]) or the simulator's truth shows the ego's ``target``
    maneuver, or None when neither does."""
    ego = scene.ego_index
    frames = [first_frame(labels[ego] == target)]
    extras = scene.extras
    if target in LANE_CHANGE_SIDE and "sumo_lc_maneuver" in extras:
        frames.append(first_frame(np.asarray(extras["sumo_lc_maneuver"])[ego] == LANE_CHANGE_SIDE[target]))
    if target in TURN_CONNECTIONS and "sumo_conn_dir" in extras:
        frames.append(first_frame(np.isin(np.asarray(extras["sumo_conn_dir"])[ego], list(TURN_CONNECTIONS[target]))))
    found = [f for f in frames if f is not None]
    return min(found) if found else None


@dataclass(frozen=True)
class EgoLane:
    """The lane the labeler binds the ego to at the current frame."""

    row: int  # map feature index of the lane
    offset_m: float  # |lateral offset| to its centerline
    heading_deg: float  # |ego heading − lane direction|


def ego_lane(scene: Scene, cfg: LabelConfig) -> EgoLane | None:
    """The ego's lane at the current frame by the labeler's own lane matching, or None when it is bound to none."""
    ego, t = scene.ego_index, scene.current_index
    index = build_lane_index(scene, cfg.matching)
    match = match_lanes(index, scene.agent_state[ego:ego + 1], scene.agent_valid[ego:ego + 1], cfg.matching)
    lane = int(match.lane[0, t])
    if lane < 0:
        return None
    error = wrap_angle(np.asarray(float(scene.agent_state[ego, t, HEADING]) - match.lane_heading[0, t]))
    return EgoLane(int(index.rows[lane]), abs(float(match.offset[0, t])), float(np.degrees(abs(error))))


def momentum_labels(scene: Scene, cfg: LabelConfig, dt: float) -> np.ndarray:
    """The labeler's classes int8 [2, S] of the ego's future extrapolated from the current frame at constant
    velocity (row 0) and at constant speed and yaw rate of the last two frames (row 1)."""
    ego, t = scene.ego_index, scene.current_index
    prev = max(t - 1, 0)  # no previous frame at t = 0: straight on
    st = scene.agent_state[ego, [prev, t]].astype(np.float64)  # [2, 9] previous and current frame
    state = torch.from_numpy(np.stack([st[:, X], st[:, Y], st[:, HEADING], np.hypot(st[:, VX], st[:, VY])], -1))
    turning = prev < t and scene.agent_valid[ego, prev]
    yaw = momentum_yaw_rate(state[0], state[1], dt) if turning else torch.zeros((), dtype=torch.float64)
    future = constant_turn_rate(state[1].expand(2, 4), torch.stack((torch.zeros(()), yaw)),
                                scene.num_steps - t - 1, dt).numpy()  # [2, S, 4]
    copies = ego_samples_scene(scene, future[..., :3], future[..., 3])
    return label_meta_actions(copies, cfg)[:, t + 1:]


def momentum_performs(momentum: np.ndarray, target: int) -> bool:
    """Whether either momentum extrapolation (labels [2, S], :func:`momentum_labels`) performs ``target``."""
    return bool(performs(momentum, target).any())


def onset_rejection(scene: Scene, labels: np.ndarray, target: int, rule: OnsetRule, lane: EgoLane | None,
                    dt: float, momentum: np.ndarray) -> str | None:
    """Why a maneuver target fails the onset rule (``early_onset`` / ``no_lane`` / ``off_center`` /
    ``misaligned`` / ``momentum_performs``), or None when it passes (keep lane always passes). ``lane``:
    :func:`ego_lane`; ``momentum``: :func:`momentum_labels`."""
    if target not in LANE_CHANGE_SIDE and target not in TURN_CONNECTIONS:
        return None
    onset = maneuver_onset(scene, labels, target)
    if onset is not None and onset <= scene.current_index + rule.margin_frames(dt):
        return "early_onset"
    if lane is None:
        return "no_lane"
    if lane.offset_m > rule.max_lane_offset_m:
        return "off_center"
    if lane.heading_deg > rule.max_lane_heading_deg:
        return "misaligned"
    if momentum_performs(momentum, target):
        return "momentum_performs"
    return None
