"""Distribution of the accelerations and yaw rates implied by logged tracks (to justify the grid).

Controls are finite differences over consecutive valid frames: a = Δv / dt with
v = |(vx, vy)|, ω = wrap(Δθ) / dt. Yaw rates are only counted where the agent
moves (mean speed of the pair above ``min_speed``): a stopped agent's heading
carries no turning information. Percentiles are per agent type.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from arma.data.codes import AgentType
from arma.data.scene import DT, Scene
from arma.kinematics.config import InferenceConfig
from arma.kinematics.tracks import AgentTracks

PERCENTILES = (0.1, 1.0, 50.0, 99.0, 99.9)
ACC_OUTLIER = 5.0  # m/s², |a| above which a pair counts as an outlier
YAW_OUTLIER = 1.0  # rad/s
_MIN_SPEED = InferenceConfig.min_speed


def scene_controls(scene: Scene, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per valid pair of consecutive frames: (agent type, acceleration, yaw rate, mean speed), each [P]."""
    tr = AgentTracks.from_scene(scene)
    pair = tr.valid[:, 1:] & tr.valid[:, :-1]  # [N, T-1]
    acc = np.diff(tr.speed, axis=1) / dt
    yaw = (np.remainder(np.diff(tr.heading, axis=1) + np.pi, 2 * np.pi) - np.pi) / dt
    speed = 0.5 * (tr.speed[:, 1:] + tr.speed[:, :-1])
    types = np.broadcast_to(tr.agent_type[:, None], pair.shape)
    return types[pair], acc[pair], yaw[pair], speed[pair]


def _percentiles(values: np.ndarray, percentiles: tuple[float, ...]) -> dict[str, float]:
    if values.size == 0:
        return {}
    return {f"p{p:g}": float(v) for p, v in zip(percentiles, np.percentile(values, percentiles), strict=True)}


def action_statistics(scenes: Iterable[Scene], dt: float = DT, percentiles: tuple[float, ...] = PERCENTILES,
                      min_speed: float = _MIN_SPEED) -> dict[str, dict[str, object]]:
    """Per agent type name: ``count`` (pairs), ``moving`` (pairs above ``min_speed``), ``acc`` and ``yaw``
    percentiles (yaw over moving pairs only), and the outlier fractions |a| > ACC_OUTLIER and
    |ω| > YAW_OUTLIER (moving pairs)."""
    parts = [scene_controls(s, dt) for s in scenes]
    types, acc, yaw, speed = (np.concatenate([p[i] for p in parts]) if parts else np.zeros(0) for i in range(4))
    out: dict[str, dict[str, object]] = {}
    for code in np.unique(types).astype(int):
        sel = types == code
        moving = sel & (speed > min_speed)
        out[AgentType(code).name.lower()] = {
            "count": int(sel.sum()),
            "moving": int(moving.sum()),
            "acc": _percentiles(acc[sel], percentiles),
            "yaw": _percentiles(yaw[moving], percentiles),
            "acc_outliers": float(np.mean(np.abs(acc[sel]) > ACC_OUTLIER)),
            "yaw_outliers": float(np.mean(np.abs(yaw[moving]) > YAW_OUTLIER)) if moving.any() else 0.0,
        }
    return out
