"""One mapping between the state layouts, so that rollouts can be compared with logs.

=================================  ======================================  ==========================
Layout                             Channels                                Agents
=================================  ======================================  ==========================
``Scene.agent_state`` [N, T, 9]    x, y, z, heading, vx, vy, l, w, h       every agent of the scene
cache ``log_state`` [n, T, 5]      x, y, heading, vx, vy                   the sample's n agents
``ModelBatch`` / ``RolloutResult`` x, y, θ, v (speed >= 0)                 the sample's n agents,
  / CTRA state [..., 4]                                                    rows = ``agent_index``
submission [R, A, 80] each         x, y, z, heading                        objects valid at current
=================================  ======================================  ==========================

x, y are box centres in the scene frame (m), heading / θ counter-clockwise from +x (rad); ``agent_index`` maps a
sample row to its scene row. A rollout has no z: it is the logged z of the current frame, held (on the flat SUMO
maps 0; on WOMD the ground height under the agent at the start, which the sim-agents metrics use only through 3-D
box overlap). Velocity from a rollout is v (cos θ, sin θ). Box sizes are those of the current frame, as the
official sim-agents metrics take them for logs and rollouts alike.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from arma.data.scene import HEADING, LENGTH, VX, VY, Scene, X, Y, Z
from arma.labels.features import wrap_angle
from arma.labels.labeler import frame_dt

# RolloutResult / ModelBatch channels
R_X, R_Y, R_THETA, R_V = range(4)


@dataclass
class ScenePoses:
    """Future poses of a scene's objects in the submission layout, and how they were obtained."""

    object_id: np.ndarray  # int64 [A], the objects valid at the current frame, in scene order
    x: np.ndarray  # float32 [R, A, S]
    y: np.ndarray
    z: np.ndarray
    heading: np.ndarray
    extrapolated: np.ndarray  # bool [A]: valid at the current frame but not in the sample (held at constant velocity)


def constant_velocity_future(scene: Scene, rows: np.ndarray, steps: int) -> np.ndarray:
    """[len(rows), steps, 3] x, y, heading of scene rows held at their current velocity and heading."""
    t = scene.current_index
    now = scene.agent_state[rows, t].astype(np.float64)  # [A, 9]
    dt = np.arange(1, steps + 1) * frame_dt(scene)  # [S]
    xy = now[:, None, [X, Y]] + now[:, None, [VX, VY]] * dt[None, :, None]
    heading = np.broadcast_to(now[:, None, HEADING], xy.shape[:2])
    return np.concatenate((xy, heading[..., None]), axis=-1)


def submission_poses(scene: Scene, states: np.ndarray, agent_index: np.ndarray, simulated: np.ndarray,
                     steps: int) -> ScenePoses:
    """The future ``steps`` frames of every object valid at the current frame, from rollout ``states``
    [R, n, T, 4] of the sample rows ``agent_index`` [n] (scene rows) with ``simulated`` [n]. Objects the sample
    left out (``preprocess.max_agents``) continue at constant velocity and are flagged in ``extrapolated``."""
    t = scene.current_index
    if states.shape[2] < t + 1 + steps:
        raise ValueError(f"scene {scene.scenario_id!r}: rollout has {states.shape[2]} frames, need {t + 1 + steps}")
    rows = np.flatnonzero(scene.agent_valid[:, t])  # [A] scene rows
    sample_row = np.full(scene.num_agents, -1, np.int64)
    sample_row[agent_index[simulated]] = np.flatnonzero(simulated)
    r = states.shape[0]
    pose = np.zeros((r, rows.shape[0], steps, 3))
    from_rollout = sample_row[rows] >= 0
    future = states[:, sample_row[rows[from_rollout]], t + 1:t + 1 + steps]  # [R, a, S, 4]
    pose[:, from_rollout] = future[..., [R_X, R_Y, R_THETA]]
    missing = rows[~from_rollout]
    pose[:, ~from_rollout] = constant_velocity_future(scene, missing, steps)[None]
    heading = wrap_angle(pose[..., 2])
    z = np.broadcast_to(scene.agent_state[rows, t, Z][None, :, None], heading.shape)
    as32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    return ScenePoses(object_id=scene.agent_id[rows].astype(np.int64), x=as32(pose[..., 0]), y=as32(pose[..., 1]),
                      z=as32(z), heading=as32(heading), extrapolated=~from_rollout)


def scene_with_future(scene: Scene, rows: np.ndarray, pose: np.ndarray, speed: np.ndarray | None = None) -> Scene:
    """A copy of ``scene`` whose scene ``rows`` [A] follow ``pose`` [A, S, 3] (x, y, heading) over the S frames
    after the current one (valid there), velocity from ``speed`` [A, S] or finite differences; z and sizes held
    from the current frame. The labeler and the metrics judge a rollout through this scene."""
    t = scene.current_index
    steps = pose.shape[1]
    state = scene.agent_state.copy()
    valid = scene.agent_valid.copy()
    fut = slice(t + 1, t + 1 + steps)
    state[rows, fut, X], state[rows, fut, Y] = pose[..., 0], pose[..., 1]
    state[rows, fut, HEADING] = wrap_angle(pose[..., 2])
    if speed is None:
        dt = frame_dt(scene)
        prev = np.concatenate((scene.agent_state[rows, t, None, X:Y + 1], pose[:, :-1, :2]), axis=1)
        speed = np.linalg.norm(pose[..., :2] - prev, axis=-1) / dt
    state[rows, fut, VX] = speed * np.cos(pose[..., 2])
    state[rows, fut, VY] = speed * np.sin(pose[..., 2])
    state[rows, fut, Z:Z + 1] = scene.agent_state[rows, t, None, Z:Z + 1]
    state[rows, fut, LENGTH:] = scene.agent_state[rows, t, None, LENGTH:]
    valid[rows, fut] = True
    return dataclasses.replace(scene, agent_state=state.astype(np.float32), agent_valid=valid)
