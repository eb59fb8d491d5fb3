"""Map inputs of the model: polylines cut into segments, each resampled in its own local frame (App. B.2).

Every map feature is cut into pieces of at most ``segment_length`` m; each piece
is resampled to ``num_points`` points by arc length and expressed in a local
frame with its origin at the piece's midpoint and +x toward the next point.
The pose (x, y, θ) of that frame is what RoPE attention sees; the points in it
carry only shape. Polygons are walked closed; stop signs become one point
repeated. Each token inherits its feature's type, speed limit and signal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arma.data.codes import POLYGON_TYPES, SignalState
from arma.data.scene import Scene, X, Y
from arma.utils.errors import UserError


@dataclass(frozen=True)
class MapTokenConfig:
    num_points: int = 10  # points per token
    segment_length: float = 20.0  # m, longest piece of a polyline per token
    max_tokens: int = 512  # nearest to the ego's current position first

    def __post_init__(self) -> None:
        if self.num_points < 2:
            raise UserError(f"preprocess.map.num_points={self.num_points} must be >= 2")
        if self.segment_length <= 0:
            raise UserError(f"preprocess.map.segment_length={self.segment_length} must be > 0")
        if self.max_tokens < 1:
            raise UserError(f"preprocess.map.max_tokens={self.max_tokens} must be >= 1")


@dataclass
class MapTokens:
    points: np.ndarray  # float32 [K, P, 2], local frame
    pose: np.ndarray  # float32 [K, 3]: x, y, θ of the local frame
    type: np.ndarray  # int16 [K], MapType
    attr: np.ndarray  # float32 [K, 2]: speed limit (m/s), piece length (m)
    signal: np.ndarray  # int8 [T, K], SignalState of the token's lane per frame
    feature: np.ndarray  # int64 [K], index of the source feature in the scene


NUM_MAP_ATTR = 2


def _polyline_points(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """All map points [P', 2] with polygons closed (first point repeated), and their CSR offsets [K+1]."""
    counts = np.diff(scene.map_offsets)
    closed = np.isin(scene.map_type, list(POLYGON_TYPES)) & (counts > 2)
    counts2 = counts + closed
    starts2 = np.concatenate([[0], np.cumsum(counts2)])
    local = np.arange(starts2[-1]) - np.repeat(starts2[:-1], counts2)
    idx = np.repeat(scene.map_offsets[:-1], counts2) + local % np.repeat(counts, counts2)
    return scene.map_points[idx, :2].astype(np.float64), starts2


def _pieces(pts: np.ndarray, offsets: np.ndarray, cfg: MapTokenConfig) -> tuple[np.ndarray, np.ndarray,
                                                                                   np.ndarray]:
    """Pieces resampled by arc length: points [M, P, 2], source feature [M], piece length [M]."""
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    step[offsets[1:-1] - 1] = 1.0  # a gap between features keeps interpolation inside each one
    s = np.concatenate([[0.0], np.cumsum(step)])
    s0, s1 = s[offsets[:-1]], s[offsets[1:] - 1]
    length = s1 - s0  # [K]
    n_pieces = np.maximum(np.ceil(length / cfg.segment_length).astype(np.int64), 1)
    feature = np.repeat(np.arange(length.shape[0]), n_pieces)  # [M]
    j = np.arange(feature.shape[0]) - np.repeat(np.cumsum(n_pieces) - n_pieces, n_pieces)
    piece_len = length[feature] / n_pieces[feature]
    a = s0[feature] + j * piece_len
    u = a[:, None] + piece_len[:, None] * np.linspace(0.0, 1.0, cfg.num_points)[None]  # [M, P]
    xy = np.stack([np.interp(u, s, pts[:, 0]), np.interp(u, s, pts[:, 1])], axis=-1)
    return xy, feature, piece_len


def _to_local(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pieces [M, P, 2] → (points in their local frames [M, P, 2], poses [M, 3])."""
    mid = xy.shape[1] // 2
    origin = xy[:, mid]
    ahead = xy[:, mid + 1] - origin
    short = np.linalg.norm(ahead, axis=1) < 1e-6
    ahead[short] = (xy[:, -1] - xy[:, 0])[short]
    theta = np.where(np.linalg.norm(ahead, axis=1) > 1e-6, np.arctan2(ahead[:, 1], ahead[:, 0]), 0.0)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    rel = xy - origin[:, None]
    local = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], axis=-1)
    return local, np.concatenate([origin, theta[:, None]], axis=1)


def map_tokens(scene: Scene, cfg: MapTokenConfig) -> MapTokens:
    """Tokens of every map feature of ``scene``, the ``max_tokens`` nearest to the ego."""
    xy, feature, piece_len = _pieces(*_polyline_points(scene), cfg)
    local, pose = _to_local(xy)
    ego_xy = scene.agent_state[scene.ego_index, scene.current_index, X:Y + 1]
    order = np.sort(np.argsort(np.linalg.norm(pose[:, :2] - ego_xy, axis=1), kind="stable")[:cfg.max_tokens])
    feature = feature[order]
    attr = np.stack([scene.map_speed_limit[feature], piece_len[order]], axis=1)
    return MapTokens(
        points=local[order].astype(np.float32),
        pose=pose[order].astype(np.float32),
        type=scene.map_type[feature].astype(np.int16),
        attr=attr.astype(np.float32),
        signal=_token_signals(scene, feature),
        feature=feature.astype(np.int64),
    )


def _token_signals(scene: Scene, feature: np.ndarray) -> np.ndarray:
    """Signal state per frame of each token's lane, UNKNOWN where none. → int8 [T, K]."""
    out = np.full((scene.num_steps, feature.shape[0]), SignalState.UNKNOWN, np.int8)
    if scene.signal_lane_id.size == 0:
        return out
    column = {int(lane): s for s, lane in enumerate(scene.signal_lane_id)}
    feature_signal = np.array([column.get(int(scene.map_id[k]), -1) for k in feature], np.int64)
    has = feature_signal >= 0
    out[:, has] = scene.signal_state[:, feature_signal[has]]
    return out
