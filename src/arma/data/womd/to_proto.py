"""Canonical :class:`Scene` -> Scenario proto, the exact inverse of :mod:`arma.data.womd.from_proto`.

Every signal lane is written at every frame (UNKNOWN included) so the lane order and
all-UNKNOWN lanes survive the round trip. Extras other than the tracks-to-predict
difficulty have no place in a Scenario and are not written.
"""

from __future__ import annotations

import numpy as np

from arma.data.codes import LANE_TYPES, ROAD_EDGE_TYPES, ROAD_LINE_TYPES, MapType
from arma.data.scene import HEADING, HEIGHT, LENGTH, TOPOLOGY_FIELDS, VX, VY, WIDTH, Scene, X, Y, Z
from arma.data.womd import wire
from arma.data.womd.from_proto import DIFFICULTY_KEY, FEATURE_KINDS, MPH_TO_MPS, TYPE_OFFSET
from arma.data.womd.proto import map_pb2, scenario_pb2

_INT32 = np.iinfo(np.int32)
# wire.STATE columns from Scene channels.
_STATE_CHANNELS = [X, Y, Z, LENGTH, WIDTH, HEIGHT, HEADING, VX, VY]
_POLYGON_KIND = {int(MapType.CROSSWALK): "crosswalk", int(MapType.SPEED_BUMP): "speed_bump",
                 int(MapType.DRIVEWAY): "driveway"}
# Topology fields each MapFeature kind can hold.
_CARRIES = {"lane": ("map_entry", "map_exit", "map_left", "map_right"), "stop_sign": ("map_stop_lanes",)}


class ExportError(ValueError):
    """A scene has data a Scenario cannot hold; names the scene and the field."""

    def __init__(self, scenario_id: str, field_name: str, reason: str):
        self.field = field_name
        super().__init__(f"scene {scenario_id!r}, field {field_name!r}: {reason}")


def scene_to_scenario(scene: Scene) -> scenario_pb2.Scenario:
    """Build the Scenario proto of ``scene``."""
    proto = scenario_pb2.Scenario(
        scenario_id=scene.scenario_id,
        timestamps_seconds=scene.timestamps.tolist(),
        current_time_index=int(scene.current_index),
        sdc_track_index=int(scene.ego_index),
        objects_of_interest=_int32(scene, "agent_id", scene.agent_id[scene.interest_index]).tolist(),
    )
    _add_tracks(proto, scene)
    difficulty = scene.extras.get(DIFFICULTY_KEY, np.zeros(scene.predict_index.shape, np.int8))  # [M]
    if difficulty.shape != scene.predict_index.shape:
        raise ExportError(scene.scenario_id, f"extras.{DIFFICULTY_KEY}",
                          f"shape {difficulty.shape}, expected {scene.predict_index.shape}")
    for index, level in zip(scene.predict_index.tolist(), difficulty.tolist(), strict=True):
        proto.tracks_to_predict.add(track_index=index, difficulty=level)
    _add_map(proto, scene)
    _add_signals(proto, scene)
    return proto


def _int32(scene: Scene, name: str, values: np.ndarray) -> np.ndarray:
    if values.size and (values.min() < _INT32.min or values.max() > _INT32.max):
        raise ExportError(scene.scenario_id, name, "ids outside int32 (Track.id is int32)")
    return values


def _add_tracks(proto: scenario_pb2.Scenario, scene: Scene) -> None:
    values = np.concatenate([scene.agent_state[..., _STATE_CHANNELS].astype(np.float64),
                             scene.agent_valid[..., None]], axis=-1)  # [N, T, 10]
    states = wire.encode(wire.STATE, 3, values.reshape(-1, values.shape[-1]))
    size = scene.num_steps * wire.STATE.entry_dtype.itemsize
    ids = _int32(scene, "agent_id", scene.agent_id).tolist()
    for i, (agent, kind) in enumerate(zip(ids, scene.agent_type.tolist(), strict=True)):
        track = proto.tracks.add(id=agent, object_type=kind)
        track.MergeFromString(states[i * size:(i + 1) * size])


def _add_map(proto: scenario_pb2.Scenario, scene: Scene) -> None:
    kinds = [_kind(scene, k) for k in range(scene.num_map_features)]
    numbers = np.asarray([FEATURE_KINDS[kind][1] if kind in FEATURE_KINDS else 1 for kind in kinds])  # [K]
    counts = np.diff(scene.map_offsets)  # [K]
    entries = wire.encode(wire.POINT, np.repeat(numbers, counts), scene.map_points.astype(np.float64))
    item = wire.POINT.entry_dtype.itemsize
    code = scene.map_type.tolist()
    speed = scene.map_speed_limit.astype(np.float64) / MPH_TO_MPS  # [K]
    for k, kind in enumerate(kinds):
        feature = proto.map_features.add(id=int(scene.map_id[k]))
        sub = getattr(feature, kind)
        if kind == "stop_sign":
            _add_stop_sign(sub, scene, k)
            continue
        sub.MergeFromString(entries[scene.map_offsets[k] * item:scene.map_offsets[k + 1] * item])
        if kind in TYPE_OFFSET:
            sub.type = code[k] - TYPE_OFFSET[kind]
        if kind == "lane":
            if speed[k] > 0:
                sub.speed_limit_mph = float(speed[k])
            sub.entry_lanes.extend(scene.map_entry[k].tolist())
            sub.exit_lanes.extend(scene.map_exit[k].tolist())
            for lane in scene.map_left[k].tolist():
                sub.left_neighbors.add(feature_id=lane)
            for lane in scene.map_right[k].tolist():
                sub.right_neighbors.add(feature_id=lane)


def _kind(scene: Scene, k: int) -> str:
    """The MapFeature oneof of feature k, refusing data its kind cannot carry."""
    code = int(scene.map_type[k])
    kind = ("lane" if code in LANE_TYPES else "road_line" if code in ROAD_LINE_TYPES else
            "road_edge" if code in ROAD_EDGE_TYPES else "stop_sign" if code == MapType.STOP_SIGN else
            _POLYGON_KIND.get(code))
    if kind is None:
        raise ExportError(scene.scenario_id, "map_type", f"feature {k}: code {code} has no MapFeature kind")
    for name in TOPOLOGY_FIELDS:
        if getattr(scene, name)[k].size and name not in _CARRIES.get(kind, ()):
            raise ExportError(scene.scenario_id, name, f"feature {k} ({kind}) cannot carry {name}")
    if kind != "lane" and scene.map_speed_limit[k] != 0:
        raise ExportError(scene.scenario_id, "map_speed_limit", f"feature {k} ({kind}) is not a lane")
    return kind


def _add_stop_sign(sub: map_pb2.StopSign, scene: Scene, k: int) -> None:
    points = scene.polyline(k)  # [n, 3]
    if points.shape[0] != 1:
        raise ExportError(scene.scenario_id, "map_points",
                          f"stop sign {k} has {points.shape[0]} points, not 1")
    x, y, z = points[0].astype(np.float64).tolist()
    sub.lane.extend(scene.map_stop_lanes[k].tolist())
    sub.position.x, sub.position.y, sub.position.z = x, y, z


def _add_signals(proto: scenario_pb2.Scenario, scene: Scene) -> None:
    lanes = scene.signal_lane_id.tolist()
    stops = scene.signal_stop_point.astype(np.float64).tolist()
    for states in scene.signal_state.tolist():  # [S] per frame
        frame = proto.dynamic_map_states.add()
        for lane, state, (x, y, z) in zip(lanes, states, stops, strict=True):
            lane_state = frame.lane_states.add(lane=lane, state=state)
            lane_state.stop_point.x, lane_state.stop_point.y, lane_state.stop_point.z = x, y, z
