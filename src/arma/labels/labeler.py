"""Frame-level meta-action labels of a scene (paper App. C), from tracks and map only.

Priority where criteria overlap (highest first):
IGNORE (invalid frame or not a vehicle) > STATIONARY > U-turn > turn > lane change > keep lane.
Stationary wins because a stopped agent performs no maneuver; a U-turn is a turn with a larger
heading change; a turn beats a lane change because a lane binding switch inside a curve is more
often a junction-lane artefact than a maneuver. Runs shorter than ``min_duration_frames`` then
merge into a neighbouring run (IGNORE runs are never changed nor copied).

Signs follow the standard math convention (counter-clockwise = left = positive curvature and
positive lateral offset to the left of the lane direction); the paper's text states the
opposite sign for turns (its frame differs), the classes are the same.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from arma.data.codes import AgentType
from arma.data.scene import Scene
from arma.labels.config import LabelConfig, label_config
from arma.labels.features import kinematics, stationary_mask
from arma.labels.lane_changes import lane_change_labels
from arma.labels.lane_matching import build_lane_index, match_lanes
from arma.labels.meta_action import MetaAction
from arma.labels.runs import suppress_short_runs
from arma.labels.turns import turn_labels


def judged_frames(scene: Scene) -> np.ndarray:
    """Frames the labeler judges: valid frames of vehicles. Bool [N, T]."""
    return scene.agent_valid & (scene.agent_type == AgentType.VEHICLE)[:, None]


def frame_dt(scene: Scene) -> float:
    """Frame period in seconds."""
    return float(np.median(np.diff(scene.timestamps))) if scene.num_steps > 1 else 0.1


def label_meta_actions(scene: Scene, cfg: LabelConfig | Mapping[str, Any] | None = None) -> np.ndarray:
    """Frame-level meta-actions (:class:`MetaAction` codes) of every agent, int8 [N, T]."""
    cfg = label_config(cfg)
    judged = judged_frames(scene)  # [N, T]
    labels = np.full(judged.shape, MetaAction.IGNORE, np.int8)
    rows = np.flatnonzero(judged.any(axis=1))
    if rows.size == 0:
        return labels
    valid = judged[rows]  # [V, T]
    state = scene.agent_state[rows]  # [V, T, 9]
    dt = frame_dt(scene)
    kin = kinematics(state, valid, dt, cfg.window_half, cfg.min_curvature_speed, cfg.curvature_from)
    index = build_lane_index(scene, cfg.matching)
    match = match_lanes(index, state, valid, cfg.matching)

    sub = np.full(valid.shape, MetaAction.KEEP_LANE, np.int8)  # lowest priority first
    lane_change = lane_change_labels(match, index.relation, kin, valid, dt, cfg)
    sub = np.where(lane_change != MetaAction.KEEP_LANE, lane_change, sub)
    turn = turn_labels(kin, valid, match, cfg)
    sub = np.where(turn != MetaAction.KEEP_LANE, turn, sub)
    sub = np.where(stationary_mask(kin, valid, cfg.eps_v, cfg.eps_s), np.int8(MetaAction.STATIONARY), sub)
    sub = np.where(valid, sub, np.int8(MetaAction.IGNORE)).astype(np.int8)
    labels[rows] = suppress_short_runs(sub, cfg.min_duration_frames, MetaAction.IGNORE)
    return labels
