"""Judge the ego's sampled futures of one benchmark scene: labels by the labeler, and the reasonableness checks of
:mod:`arma.metrics.decision` (collision, off-road, other maneuvers, kinematic feasibility)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from arma.data.scene import HEADING, HEIGHT, LENGTH, WIDTH, Scene, X, Y, Z
from arma.evaluation.poses import R_THETA, R_V, R_X, R_Y, scene_with_future
from arma.labels import LabelConfig, label_meta_actions
from arma.metrics.decision import collides, feasible, other_maneuver, performs
from arma.metrics.offroad import box_offroad


@dataclass(frozen=True)
class Bounds:
    """The token grid's kinematic range (a sample outside it is infeasible)."""

    max_acc: float
    max_yaw_rate: float
    dt: float


@dataclass
class Judgement:
    """Per sample of one scene."""

    labels: np.ndarray  # int8 [R, S] the labeler's classes of the ego's generated future
    performed: np.ndarray  # bool [R]
    collision: np.ndarray  # bool [R]
    offroad: np.ndarray  # bool [R]
    other_maneuver: np.ndarray  # bool [R]
    feasible: np.ndarray  # bool [R]

    @property
    def reasonable(self) -> np.ndarray:
        """Performed and reasonable, bool [R]."""
        return self.performed & ~self.collision & ~self.offroad & ~self.other_maneuver & self.feasible


def ego_samples_scene(scene: Scene, pose: np.ndarray, speed: np.ndarray) -> Scene:
    """A scene of R copies of the ego, copy r following sample r. pose [R, S, 3], speed [R, S]."""
    r, ego = pose.shape[0], scene.ego_index
    rows = np.full(r, ego)
    copies = dataclasses.replace(
        scene, agent_id=np.arange(r, dtype=np.int64), agent_type=scene.agent_type[rows],
        agent_state=scene.agent_state[rows], agent_valid=scene.agent_valid[rows], ego_index=0,
        predict_index=np.zeros(0, np.int64), interest_index=np.zeros(0, np.int64), extras={})
    return scene_with_future(copies, np.arange(r), pose, speed)


def future_boxes(scene: Scene, states: np.ndarray, agent_index: np.ndarray, simulated: np.ndarray,
                 steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (x, y, heading, length, width) of every scene agent over the S future frames per sample, simulated
    ones from the rollout, the others from the log: [R, N, S, 5] and validity [R, N, S]."""
    t, r = scene.current_index, states.shape[0]
    fut = slice(t + 1, t + 1 + steps)
    log = scene.agent_state[:, fut]  # [N, S, 9]
    boxes = np.broadcast_to(log[None][..., [X, Y, HEADING, LENGTH, WIDTH]], (r, *log.shape[:2], 5)).copy()
    valid = np.broadcast_to(scene.agent_valid[None, :, fut], boxes.shape[:3]).copy()
    rows = agent_index[simulated]
    sim = states[:, simulated, t + 1:t + 1 + steps]  # [R, a, S, 4]
    boxes[:, rows, :, 0:3] = sim[..., [R_X, R_Y, R_THETA]]
    boxes[:, rows, :, 3:] = scene.agent_state[rows, t, None, LENGTH:WIDTH + 1][None]
    valid[:, rows] = True
    return boxes, valid


def judge_scene(scene: Scene, states: np.ndarray, agent_index: np.ndarray, simulated: np.ndarray, target: int,
                steps: int, bounds: Bounds, label_cfg: LabelConfig | Mapping[str, Any] | None) -> Judgement:
    """Judge the ego's R samples. states [R, n, T, 4] (x, y, θ, v) of the sample rows ``agent_index`` [n]
    (scene rows, the ego first) with ``simulated`` [n]; rows past n (batch padding) are ignored."""
    t, ego = scene.current_index, scene.ego_index
    states = states[:, :agent_index.shape[0]]
    if int(agent_index[0]) != ego:
        raise ValueError(f"scene {scene.scenario_id!r}: the sample's first agent is scene row {agent_index[0]}, "
                         f"not the ego (row {ego})")
    ego_states = states[:, 0, t:t + 1 + steps]  # [R, S+1, 4] current frame first
    pose = ego_states[:, 1:, [R_X, R_Y, R_THETA]]
    labels = label_meta_actions(ego_samples_scene(scene, pose, ego_states[:, 1:, R_V]), label_cfg)[:, t + 1:]
    boxes, valid = future_boxes(scene, states, agent_index, simulated, steps)
    others = np.arange(scene.num_agents) != ego
    return Judgement(
        labels=labels, performed=performs(labels, target),
        collision=collides(boxes[:, ego], boxes[:, others], valid[:, others]),
        offroad=box_offroad(scene, boxes[:, ego], float(scene.agent_state[ego, t, Z]),
                            float(scene.agent_state[ego, t, HEIGHT])).any(axis=-1),
        other_maneuver=other_maneuver(labels, target),
        feasible=feasible(ego_states[..., R_V], ego_states[..., R_THETA], bounds.dt, bounds.max_acc,
                          bounds.max_yaw_rate))
