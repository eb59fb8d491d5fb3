"""Frame-level meta-action labels of a scene (paper App. C), from tracks and map only.

Priority where criteria overlap (highest first):
IGNORE (invalid frame or not a vehicle) > STATIONARY > U-turn > turn > lane change > keep lane.
Stationary wins because a stopped agent performs no maneuver; a U-turn is a turn with a larger
heading change; a turn beats a lane change because a lane binding switch inside a curve is more
often a junction-lane artefact than a maneuver, except on the first / last frames of a turn's curved stretch
where a lane change runs on lanes parallel to its own ends and the rest of the stretch still turns
(:func:`arma.labels.lane_changes.lane_change_over_turn`: the curvature of a lane change just before or after a
turn merges into the turn's stretch). Runs shorter than ``min_duration_frames`` then
merge into a neighbouring run (IGNORE runs are never changed nor copied).

Signs follow the standard math convention (counter-clockwise = left = positive curvature and
positive lateral offset to the left of the lane direction); the paper's text states the
opposite sign for turns (its frame differs), the classes are the same.

Bad input: a scene without lanes of ``matching.lane_types``, or an agent frame with no lane within reach
(``matching.max_distance`` and ``max_heading_deg``), has no lane binding. Such frames are labelled by kinematics
alone: STATIONARY, turns and U-turns need no map; a lane change needs a lane, so they are KEEP_LANE otherwise
(never an exception). :func:`label_scene` reports them (:meth:`LabelResult.counts`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from arma.data.codes import AgentType
from arma.data.scene import Scene
from arma.labels.config import LabelConfig, label_config
from arma.labels.features import kinematics, stationary_mask
from arma.labels.lane_changes import lane_change_labels, lane_change_over_turn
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


# Bump when the labelling rules change (not only their thresholds): preprocessing caches hash it, so caches built
# with an older labeler are not reused. 2: turns by the curved stretch, cut U-turns, lane changes without a switch.
# 3: a lane change keeps its frames at a turn's ends; a stop of any length is a stationary event.
LABELER_VERSION = 3
BAD_INPUT_KEYS = ("scenes_without_lanes", "vehicles_without_lane", "vehicle_frames_without_lane")


@dataclass(frozen=True)
class LabelResult:
    """Labels of one scene and where the lane matching found no lane within reach."""

    labels: np.ndarray  # int8 [N, T], MetaAction codes
    unmatched: np.ndarray  # bool [N, T], judged frames bound to no lane
    has_lanes: bool  # the scene has a lane the matching may bind to

    def counts(self) -> dict[str, int]:
        """Scenes without lanes (0 / 1), vehicles never bound to a lane, and judged frames bound to none."""
        judged_rows = (self.labels != MetaAction.IGNORE).any(axis=1)
        never = judged_rows & ~((~self.unmatched) & (self.labels != MetaAction.IGNORE)).any(axis=1)
        return dict(zip(BAD_INPUT_KEYS, (int(not self.has_lanes), int(never.sum()), int(self.unmatched.sum())),
                        strict=True))


def label_meta_actions(scene: Scene, cfg: LabelConfig | Mapping[str, Any] | None = None) -> np.ndarray:
    """Frame-level meta-actions (:class:`MetaAction` codes) of every agent, int8 [N, T]."""
    return label_scene(scene, cfg).labels


def label_scene(scene: Scene, cfg: LabelConfig | Mapping[str, Any] | None = None) -> LabelResult:
    """Labels of ``scene`` plus the frames without a lane (see the module docstring for how they are labelled)."""
    cfg = label_config(cfg)
    judged = judged_frames(scene)  # [N, T]
    labels = np.full(judged.shape, MetaAction.IGNORE, np.int8)
    unmatched = np.zeros(judged.shape, bool)
    index = build_lane_index(scene, cfg.matching)
    rows = np.flatnonzero(judged.any(axis=1))
    if rows.size == 0:
        return LabelResult(labels, unmatched, index.num_lanes > 0)
    valid = judged[rows]  # [V, T]
    state = scene.agent_state[rows]  # [V, T, 9]
    dt = frame_dt(scene)
    kin = kinematics(state, valid, dt, cfg.window_half, cfg.min_curvature_speed, cfg.curvature_from)
    match = match_lanes(index, state, valid, cfg.matching)

    sub = np.full(valid.shape, MetaAction.KEEP_LANE, np.int8)  # lowest priority first
    lane_change = lane_change_labels(match, index, kin, valid, dt, cfg)
    sub = np.where(lane_change != MetaAction.KEEP_LANE, lane_change, sub)
    turn = turn_labels(kin, valid, match, index, cfg)
    turn_wins = (turn != MetaAction.KEEP_LANE) & ~lane_change_over_turn(lane_change, turn, match, kin, cfg)
    sub = np.where(turn_wins, turn, sub)
    stationary = stationary_mask(kin, valid, cfg.eps_v, cfg.eps_s, cfg.min_duration_frames)
    sub = np.where(stationary, np.int8(MetaAction.STATIONARY), sub)
    sub = np.where(valid, sub, np.int8(MetaAction.IGNORE)).astype(np.int8)
    labels[rows] = suppress_short_runs(sub, cfg.min_duration_frames, MetaAction.IGNORE)
    unmatched[rows] = valid & (match.lane < 0)
    return LabelResult(labels, unmatched, index.num_lanes > 0)
