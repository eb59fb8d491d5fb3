"""Scenario proto -> canonical :class:`Scene` (every field the schema holds).

Lane references (entry/exit lanes, neighbours, stop-sign lanes, signal lanes) that
name no lane of the scene are dropped and counted, as are object-of-interest ids that
name no track and map features without points; nothing is dropped silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from google.protobuf.message import Message

from arma.data.codes import ROAD_EDGE_OFFSET, ROAD_LINE_OFFSET, MapType, SignalState, is_lane
from arma.data.scene import HEADING, TOPOLOGY_FIELDS, IdLists, Scene
from arma.data.womd import wire
from arma.data.womd.proto import map_pb2, scenario_pb2

MPH_TO_MPS = 0.44704
DIFFICULTY_KEY = "womd_predict_difficulty"

# oneof name -> (points field of the sub-message, its number, fixed map type or None for "from sub.type").
FEATURE_KINDS: dict[str, tuple[str, int, int | None]] = {
    "lane": ("polyline", 8, None),
    "road_line": ("polyline", 2, None),
    "road_edge": ("polyline", 2, None),
    "crosswalk": ("polygon", 1, int(MapType.CROSSWALK)),
    "speed_bump": ("polygon", 1, int(MapType.SPEED_BUMP)),
    "driveway": ("polygon", 1, int(MapType.DRIVEWAY)),
}
TYPE_OFFSET = {"lane": 0, "road_line": ROAD_LINE_OFFSET, "road_edge": ROAD_EDGE_OFFSET}
# Scene state channels x, y, z, heading, vx, vy, length, width, height from wire.STATE columns.
_STATE_COLUMNS = [0, 1, 2, 6, 7, 8, 3, 4, 5]
_VALID_COLUMN = 9
REQUIRED_FIELDS = ("scenario_id", "current_time_index", "sdc_track_index")
DANGLING_FIELDS = ("map_entry", "map_exit", "map_left", "map_right", "map_stop_lanes", "signal_lane_id",
                   "objects_of_interest", "empty_map_features")


class ConversionError(ValueError):
    """The proto cannot become a Scene; names the proto field."""

    def __init__(self, field_name: str, reason: str):
        self.field = field_name
        self.reason = reason
        super().__init__(f"field {field_name!r}: {reason}")


@dataclass
class Converted:
    """A converted scene and the references dropped from it, by Scene field."""

    scene: Scene
    dangling: dict[str, int] = field(default_factory=dict)


def scenario_to_scene(proto: scenario_pb2.Scenario) -> Converted:
    """Convert one Scenario (not validated: see :func:`arma.data.womd.reader.read_scenarios`)."""
    dangling = dict.fromkeys(DANGLING_FIELDS, 0)
    for name in REQUIRED_FIELDS:
        if not proto.HasField(name):
            raise ConversionError(name, "not set (not a Scenario?)")
    timestamps = np.asarray(proto.timestamps_seconds, np.float64)  # [T]
    if timestamps.size == 0:
        raise ConversionError("timestamps_seconds", "empty (not a Scenario?)")
    agent_id, agent_type, state, valid = _tracks(proto, timestamps.size)
    interest, missing = _interest(proto, agent_id)
    dangling["objects_of_interest"] = missing
    map_arrays, lane_lists, empty = _map(proto)
    dangling["empty_map_features"] = empty
    lane_ids = map_arrays["map_id"][is_lane(map_arrays["map_type"])]
    topology = {}
    for name, lists in lane_lists.items():
        topology[name], dangling[name] = _keep_lanes(lists, lane_ids)
    signals = _signals(proto, timestamps.size, lane_ids)
    signal_lane_id, signal_state, stop_point, dangling["signal_lane_id"] = signals
    predict = np.asarray([p.track_index for p in proto.tracks_to_predict], np.int64)  # [M]
    difficulty = np.asarray([p.difficulty for p in proto.tracks_to_predict], np.int8)  # [M]
    scene = Scene(
        scenario_id=proto.scenario_id,
        timestamps=timestamps,
        current_index=int(proto.current_time_index),
        agent_id=agent_id,
        agent_type=agent_type,
        agent_state=state,
        agent_valid=valid,
        ego_index=int(proto.sdc_track_index),
        predict_index=predict,
        interest_index=interest,
        **map_arrays,
        **topology,
        signal_lane_id=signal_lane_id,
        signal_state=signal_state,
        signal_stop_point=stop_point,
        extras={DIFFICULTY_KEY: difficulty},
    )
    return Converted(scene, dangling)


def _tracks(proto: scenario_pb2.Scenario, num_steps: int) -> tuple[np.ndarray, ...]:
    """agent_id int64 [N], agent_type int8 [N], agent_state float32 [N, T, 9], agent_valid bool [N, T]."""
    tracks = list(proto.tracks)
    if not tracks:
        raise ConversionError("tracks", "no tracks (not a Scenario?)")
    values, counts = wire.decode(tracks, [3] * len(tracks), wire.STATE)  # [N*T, 10]
    wrong = np.flatnonzero(counts != num_steps)
    if wrong.size:
        raise ConversionError(f"tracks[{wrong[0]}].states",
                              f"{counts[wrong[0]]} states, expected one per timestamp ({num_steps})")
    values = values.reshape(len(tracks), num_steps, -1)  # [N, T, 10]
    valid = values[..., _VALID_COLUMN] != 0  # [N, T]
    state = values[..., _STATE_COLUMNS]  # [N, T, 9]
    heading = state[..., HEADING]
    outside = (heading < -np.pi) | (heading >= np.pi)
    heading[outside] = (heading[outside] + np.pi) % (2 * np.pi) - np.pi
    state[~valid] = 0.0
    agent_id = np.asarray([t.id for t in tracks], np.int64)
    agent_type = np.asarray([t.object_type for t in tracks], np.int8)
    return agent_id, agent_type, state.astype(np.float32), valid


def _interest(proto: scenario_pb2.Scenario, agent_id: np.ndarray) -> tuple[np.ndarray, int]:
    """Indices of the objects of interest int64 [I], and how many ids name no track."""
    ids = np.asarray(proto.objects_of_interest, np.int64)  # [I']
    found = np.isin(ids, agent_id)
    order = np.argsort(agent_id, kind="stable")
    index = order[np.searchsorted(agent_id, ids[found], sorter=order)]
    return index.astype(np.int64), int((~found).sum())


def _map(proto: scenario_pb2.Scenario) -> tuple[dict[str, np.ndarray], dict[str, list[list[int]]], int]:
    """Scene map arrays, raw lane-id lists per topology field, and how many empty features were dropped."""
    ids, types, speeds, containers, numbers = [], [], [], [], []
    lists: dict[str, list[list[int]]] = {name: [] for name in TOPOLOGY_FIELDS}
    stop_points: dict[int, tuple[float, float, float]] = {}
    empty = 0
    for k, feature in enumerate(proto.map_features):
        kind = feature.WhichOneof("feature_data")
        if kind is None:
            raise ConversionError(f"map_features[{k}]", f"feature {feature.id} has no feature data")
        sub = getattr(feature, kind)
        if kind == "stop_sign":
            if not sub.HasField("position"):
                empty += 1
                continue
            stop_points[len(ids)] = (sub.position.x, sub.position.y, sub.position.z)
            code = int(MapType.STOP_SIGN)
        else:
            points_field, number, fixed = FEATURE_KINDS[kind]
            if len(getattr(sub, points_field)) == 0:
                empty += 1
                continue
            code = fixed if fixed is not None else TYPE_OFFSET[kind] + int(sub.type)
            containers.append(sub)
            numbers.append(number)
        ids.append(feature.id)
        types.append(code)
        speeds.append(sub.speed_limit_mph * MPH_TO_MPS if kind == "lane" else 0.0)
        lane = kind == "lane"
        lists["map_entry"].append(list(sub.entry_lanes) if lane else [])
        lists["map_exit"].append(list(sub.exit_lanes) if lane else [])
        lists["map_left"].append([n.feature_id for n in sub.left_neighbors] if lane else [])
        lists["map_right"].append([n.feature_id for n in sub.right_neighbors] if lane else [])
        lists["map_stop_lanes"].append(list(sub.lane) if kind == "stop_sign" else [])
    points, counts = _points(containers, numbers, stop_points, len(ids))
    arrays = {
        "map_points": points,
        "map_offsets": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        "map_id": np.asarray(ids, np.int64),
        "map_type": np.asarray(types, np.int16),
        "map_speed_limit": np.asarray(speeds, np.float64).astype(np.float32),
    }
    return arrays, lists, empty


def _points(containers: list[Message], numbers: list[int], stop_points: dict[int, tuple[float, float, float]],
            num_features: int) -> tuple[np.ndarray, np.ndarray]:
    """map_points float32 [P, 3] and points per feature int64 [K], stop signs spliced in at their rows."""
    values, counts = wire.decode(containers, numbers, wire.POINT)  # [P', 3], [K']
    if not stop_points:
        return values.astype(np.float32), counts
    rows = np.asarray(sorted(stop_points), np.int64)  # [S] feature rows of the stop signs
    polyline_rows = np.setdiff1d(np.arange(num_features), rows)  # [K']
    all_counts = np.ones(num_features, np.int64)
    all_counts[polyline_rows] = counts
    starts = np.concatenate([[0], np.cumsum(all_counts)])[:-1]  # [K]
    points = np.zeros((int(all_counts.sum()), 3), np.float64)
    points[starts[rows]] = np.asarray([stop_points[int(r)] for r in rows], np.float64)
    points[np.repeat(starts[polyline_rows], counts) + _ranks(counts)] = values
    return points.astype(np.float32), all_counts


def _ranks(counts: np.ndarray) -> np.ndarray:
    """0..n_k-1 for every group k, concatenated: int64 [sum n]."""
    return np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)


def _keep_lanes(lists: list[list[int]], lane_ids: np.ndarray) -> tuple[IdLists, int]:
    """CSR lists restricted to ``lane_ids``, and how many references were dropped."""
    raw = IdLists.from_lists(lists)
    keep = np.isin(raw.ids, lane_ids)  # [E]
    owner = np.repeat(np.arange(len(lists)), np.diff(raw.offsets))  # [E]
    counts = np.bincount(owner[keep], minlength=len(lists))
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return IdLists(offsets, raw.ids[keep]), int((~keep).sum())


def _signals(proto: scenario_pb2.Scenario, num_steps: int,
             lane_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """signal_lane_id int64 [S] (first-seen order), signal_state int8 [T, S], signal_stop_point
    float32 [S, 3], and the number of signal lanes dropped for naming no lane."""
    frames = proto.dynamic_map_states
    if len(frames) > num_steps:
        raise ConversionError("dynamic_map_states", f"{len(frames)} frames for {num_steps} timestamps")
    column: dict[int, int] = {}
    stop: list[map_pb2.MapPoint] = []
    entries: list[tuple[int, int, int]] = []  # (frame, column, state)
    for t, frame in enumerate(frames):
        for lane_state in frame.lane_states:
            lane = lane_state.lane
            if lane not in column:
                column[lane] = len(column)
                stop.append(lane_state.stop_point)
            entries.append((t, column[lane], lane_state.state))
    lanes = np.asarray(list(column), np.int64)  # [S']
    state = np.full((num_steps, lanes.size), SignalState.UNKNOWN, np.int8)  # [T, S']
    if entries:
        t, s, v = np.asarray(entries, np.int64).T
        state[t, s] = v
    points = np.asarray([(p.x, p.y, p.z) for p in stop], np.float64).reshape(-1, 3)  # [S', 3]
    keep = np.isin(lanes, lane_ids)
    return lanes[keep], state[:, keep], points[keep].astype(np.float32), int((~keep).sum())
