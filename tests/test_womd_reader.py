"""Scenario <-> Scene: exact round trip, conversion of hand-built protos, and refused records."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from arma.data.codes import MapType, SignalState
from arma.data.scene import HEADING, VX, Scene, X, Z
from arma.data.womd import ReadReport, RecordError, read_scenarios, wire, write_scenarios
from arma.data.womd.fixtures import womd_scene
from arma.data.womd.proto import map_pb2, scenario_pb2
from arma.data.womd.tfrecord import write_records
from arma.data.womd.to_proto import ExportError, scene_to_scenario


@pytest.mark.parametrize("compress", [False, True])
def test_round_trip_is_exact(tmp_path: Path, compress: bool) -> None:
    scenes = [womd_scene(seed, num_agents=9 + seed, num_map_features=30) for seed in range(3)]
    path = tmp_path / "scenes.tfrecord"
    assert write_scenarios(path, scenes, gzip=compress) == 3
    report = ReadReport()
    back = list(read_scenarios(path, report=report))
    assert len(back) == 3 and all(a.equals(b) for a, b in zip(back, scenes, strict=True))
    assert (report.records, report.converted, report.refused) == (3, 3, [])
    assert set(report.dangling.values()) == {0}


def test_written_proto_uses_womd_units_and_codes() -> None:
    scene = womd_scene(1, num_map_features=24)
    proto = scene_to_scenario(scene)
    lane = next(f for f in proto.map_features if f.WhichOneof("feature_data") == "lane")
    assert lane.lane.speed_limit_mph == pytest.approx(13.4 / 0.44704, rel=1e-6)  # m/s -> mph
    line = next(f for f in proto.map_features if f.WhichOneof("feature_data") == "road_line")
    k = int(np.flatnonzero(scene.map_id == line.id)[0])
    assert line.road_line.type == scene.map_type[k] - 5
    assert len(line.road_line.polyline) == scene.map_offsets[k + 1] - scene.map_offsets[k]
    stop = next(f for f in proto.map_features if f.WhichOneof("feature_data") == "stop_sign")
    stop_row = int(np.flatnonzero(scene.map_id == stop.id)[0])
    assert list(stop.stop_sign.lane) == scene.map_stop_lanes[stop_row].tolist()
    assert [p.difficulty for p in proto.tracks_to_predict] == [1, 2, 1, 2]
    assert proto.tracks[3].states[20].center_x == pytest.approx(float(scene.agent_state[3, 20, X]))
    assert len(proto.dynamic_map_states) == scene.num_steps


def _state(track: scenario_pb2.Track, **fields: float) -> None:
    track.states.add(**fields)


def hand_built() -> scenario_pb2.Scenario:
    """A Scenario built field by field with the protobuf API (not by our writer)."""
    p = scenario_pb2.Scenario(scenario_id="abc123", timestamps_seconds=[0.0, 0.1, 0.2], current_time_index=1,
                              sdc_track_index=1, objects_of_interest=[7, 99])
    ego = p.tracks.add(id=7, object_type=scenario_pb2.Track.TYPE_VEHICLE)
    ped = p.tracks.add(id=3, object_type=scenario_pb2.Track.TYPE_PEDESTRIAN)
    for t in range(3):
        _state(ego, center_x=10.0 + t, center_y=2.0, center_z=0.5, length=4.5, width=2.0, height=1.5,
               heading=3.5, velocity_x=10.0, velocity_y=0.0, valid=True)
    _state(ped, center_x=-1, center_y=-1, center_z=-1, length=-1, width=-1, height=-1, heading=-1,
           velocity_x=-1, velocity_y=-1, valid=False)
    for t in (1, 2):
        _state(ped, center_x=1.0, center_y=float(t), center_z=0.0, length=0.5, width=0.5, height=1.8,
               heading=-math.pi / 2, velocity_x=0.0, velocity_y=1.0, valid=True)
    p.tracks_to_predict.add(track_index=0, difficulty=scenario_pb2.RequiredPrediction.LEVEL_2)
    lane = p.map_features.add(id=100)
    lane.lane.type = 2
    lane.lane.speed_limit_mph = 25.0
    for x in (0.0, 5.0, 10.0):
        lane.lane.polyline.add(x=x, y=1.0, z=0.25)
    lane.lane.entry_lanes.extend([101, 999])  # 999 is no feature
    lane.lane.exit_lanes.extend([101])
    lane.lane.left_neighbors.add(feature_id=101, self_start_index=0, self_end_index=2)
    lane.lane.right_neighbors.add(feature_id=200)  # a road edge, not a lane
    other = p.map_features.add(id=101)
    other.lane.type = 1
    other.lane.polyline.add(x=0.0, y=4.0)  # z unset: decoded through the attribute path
    other.lane.polyline.add(x=9.0, y=4.0, z=1.0)
    edge = p.map_features.add(id=200)
    edge.road_edge.type = 2
    for x in (0.0, 10.0):
        edge.road_edge.polyline.add(x=x, y=-2.0, z=0.0)
    line = p.map_features.add(id=300)
    line.road_line.type = 7
    line.road_line.polyline.add(x=0.0, y=3.0, z=0.0)
    sign = p.map_features.add(id=400)
    sign.stop_sign.lane.extend([100, 555])
    sign.stop_sign.position.x, sign.stop_sign.position.y, sign.stop_sign.position.z = 10.0, 0.0, 0.0
    walk = p.map_features.add(id=500)
    for x, y in ((0, 0), (1, 0), (1, 1), (0, 1)):
        walk.crosswalk.polygon.add(x=x, y=y, z=0.0)
    p.map_features.add(id=600).driveway.SetInParent()  # no polygon: dropped and counted
    for t in range(3):
        frame = p.dynamic_map_states.add()
        if t >= 1:
            s = frame.lane_states.add(lane=100, state=map_pb2.TrafficSignalLaneState.LANE_STATE_STOP)
            s.stop_point.x, s.stop_point.y, s.stop_point.z = 10.0, 1.0, 0.0
        frame.lane_states.add(lane=101, state=map_pb2.TrafficSignalLaneState.LANE_STATE_GO)
        frame.lane_states.add(lane=777, state=map_pb2.TrafficSignalLaneState.LANE_STATE_GO)  # dangling
    return p


def test_hand_built_scenario_converts_every_field(tmp_path: Path) -> None:
    path = tmp_path / "hand.tfrecord"
    write_records(path, [hand_built().SerializeToString()])
    report = ReadReport()
    (s,) = list(read_scenarios(path, report=report))
    assert s.scenario_id == "abc123" and s.current_index == 1 and s.ego_index == 1
    np.testing.assert_array_equal(s.timestamps, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(s.agent_id, [7, 3])
    np.testing.assert_array_equal(s.agent_type, [1, 2])
    np.testing.assert_array_equal(s.agent_valid, [[True, True, True], [False, True, True]])
    assert s.agent_state[0, 0, HEADING] == pytest.approx(3.5 - 2 * math.pi, abs=1e-6)  # wrapped to [-pi, pi)
    assert (s.agent_state[0, 2, X], s.agent_state[0, 0, Z], s.agent_state[0, 0, VX]) == (12.0, 0.5, 10.0)
    np.testing.assert_array_equal(s.agent_state[1, 0], np.zeros(9))  # invalid state zeroed
    np.testing.assert_allclose(s.agent_state[1, 2], [1, 2, 0, -math.pi / 2, 0, 1, 0.5, 0.5, 1.8], rtol=1e-6)
    np.testing.assert_array_equal(s.predict_index, [0])
    np.testing.assert_array_equal(s.extras["womd_predict_difficulty"], [2])
    np.testing.assert_array_equal(s.interest_index, [0])  # id 99 names no track
    np.testing.assert_array_equal(s.map_id, [100, 101, 200, 300, 400, 500])
    np.testing.assert_array_equal(s.map_type, [
        MapType.LANE_SURFACE_STREET, MapType.LANE_FREEWAY, MapType.ROAD_EDGE_MEDIAN,
        MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW, MapType.STOP_SIGN, MapType.CROSSWALK])
    np.testing.assert_array_equal(np.diff(s.map_offsets), [3, 2, 2, 1, 1, 4])
    np.testing.assert_array_equal(s.polyline(1), [[0, 4, 0], [9, 4, 1]])
    np.testing.assert_array_equal(s.polyline(4), [[10, 0, 0]])
    np.testing.assert_array_equal(s.polyline(0)[:, 2], [0.25] * 3)
    np.testing.assert_allclose(s.map_speed_limit, [25 * 0.44704, 0, 0, 0, 0, 0], rtol=1e-7)
    assert s.map_entry.to_lists()[0] == [101] and s.map_exit.to_lists()[0] == [101]
    assert s.map_left.to_lists()[0] == [101] and s.map_right.to_lists()[0] == []
    assert s.map_stop_lanes.to_lists()[4] == [100]
    np.testing.assert_array_equal(s.signal_lane_id, [101, 100])  # first-seen order, 777 dropped
    np.testing.assert_array_equal(s.signal_state, [[SignalState.GO, SignalState.UNKNOWN],
                                                   [SignalState.GO, SignalState.STOP],
                                                   [SignalState.GO, SignalState.STOP]])
    np.testing.assert_array_equal(s.signal_stop_point[1], [10, 1, 0])
    assert report.dangling == {"map_entry": 1, "map_exit": 0, "map_left": 0, "map_right": 1,
                               "map_stop_lanes": 1, "signal_lane_id": 1, "objects_of_interest": 1,
                               "empty_map_features": 1}


def test_fast_and_attribute_decoding_agree() -> None:
    proto = scene_to_scenario(womd_scene(2, num_map_features=24))
    proto.map_features[0].lane.polyline[3].ClearField("z")
    proto.tracks[1].states[5].ClearField("valid")
    subs = [getattr(f, f.WhichOneof("feature_data")) for f in proto.map_features if f.HasField("lane")]
    fast, counts = wire.decode(subs, [8] * len(subs), wire.POINT)
    slow = np.concatenate([[[p.x, p.y, p.z] for p in sub.polyline] for sub in subs])
    np.testing.assert_array_equal(fast, slow)
    assert fast[3, 2] == 0.0 and counts.tolist() == [len(sub.polyline) for sub in subs]
    states, _ = wire.decode(list(proto.tracks), [3] * len(proto.tracks), wire.STATE)
    ref = np.array([[getattr(st, n) for n in wire.STATE.names] for t in proto.tracks for st in t.states])
    np.testing.assert_array_equal(states, ref)


def _bad_scenes() -> dict[str, tuple[bytes, str, str | None]]:
    """Record bytes -> (expected reason pattern, field) for each way a record can be refused."""
    good = womd_scene(5, num_map_features=24)
    invalid_target = womd_scene(6, num_map_features=24)
    invalid_target.agent_valid[invalid_target.predict_index[1], invalid_target.current_index] = False
    no_edge = scene_to_scenario(womd_scene(7, num_map_features=24))
    kept = [f for f in no_edge.map_features if not f.HasField("road_edge")]
    del no_edge.map_features[:]
    no_edge.map_features.extend(kept)
    no_tracks = scene_to_scenario(good)
    del no_tracks.tracks[:]
    short_track = scene_to_scenario(good)
    del short_track.tracks[2].states[-1]
    return {
        "empty": (b"", "zero-length record", None),
        "garbage": (b"\xff\xff\xff\xff", "not a Scenario proto", None),
        "other_proto": (map_pb2.MapPoint(x=1.0, y=2.0, z=3.0).SerializeToString(), "not set", "scenario_id"),
        "no_tracks": (no_tracks.SerializeToString(), "no tracks", "tracks"),
        "short_track": (short_track.SerializeToString(), "90 states, expected one per timestamp",
                        "tracks[2].states"),
        "invalid_target": (scene_to_scenario(invalid_target).SerializeToString(),
                           "invalid at the current frame", "predict_index"),
        "no_road_edge": (no_edge.SerializeToString(), "no road edge", "map_features"),
    }


@pytest.mark.parametrize("case", list(_bad_scenes()))
def test_bad_record_raises_naming_file_record_and_field(tmp_path: Path, case: str) -> None:
    data, reason, field = _bad_scenes()[case]
    path = tmp_path / f"{case}.tfrecord"
    write_records(path, [scene_to_scenario(womd_scene(0)).SerializeToString(), data])
    with pytest.raises(RecordError, match=reason) as info:
        list(read_scenarios(path))
    assert (info.value.path, info.value.index, info.value.field) == (str(path), 1, field)
    assert str(info.value).startswith(f"{path}: record 1")


def test_skip_converts_the_good_records_and_lists_the_bad(tmp_path: Path) -> None:
    bad = _bad_scenes()
    good = [womd_scene(seed) for seed in (10, 11)]
    records = [scene_to_scenario(good[0]).SerializeToString(), *(d for d, _, _ in bad.values()),
               scene_to_scenario(good[1]).SerializeToString()]
    path = tmp_path / "mixed.tfrecord"
    write_records(path, records)
    report = ReadReport()
    scenes = list(read_scenarios(path, on_error="skip", report=report))
    assert [s.scenario_id for s in scenes] == ["womd0010", "womd0011"]
    assert (report.records, report.converted, len(report.refused)) == (len(records), 2, len(bad))
    assert [r["record"] for r in report.refused] == list(range(1, 1 + len(bad)))
    for refused, (_, reason, field) in zip(report.refused, bad.values(), strict=True):
        assert refused["file"] == str(path) and reason in refused["reason"] and refused["field"] == field


def test_bad_on_error_value() -> None:
    with pytest.raises(ValueError, match="on_error='ignore'"):
        next(read_scenarios("x.tfrecord", on_error="ignore"))


def test_writer_refuses_what_a_scenario_cannot_hold(tmp_path: Path) -> None:
    scene = womd_scene(3, num_map_features=24)
    edge = int(np.flatnonzero(scene.map_type == MapType.ROAD_EDGE_BOUNDARY)[0])
    scene.map_speed_limit[edge] = 5.0
    with pytest.raises(ExportError, match="map_speed_limit"):
        write_scenarios(tmp_path / "x.tfrecord", [scene])
    invalid = womd_scene(4)
    invalid.agent_valid[invalid.ego_index, invalid.current_index] = False
    with pytest.raises(ValueError, match="ego_index"):
        write_scenarios(tmp_path / "y.tfrecord", [invalid])
    assert not (tmp_path / "y.tfrecord").exists()


def test_womd_sized_scene_round_trips(tmp_path: Path) -> None:
    scene: Scene = womd_scene(9, num_agents=100, num_map_features=300, points_per_feature=133)
    write_scenarios(tmp_path / "big.tfrecord", [scene])
    (back,) = list(read_scenarios(tmp_path / "big.tfrecord"))
    assert back.equals(scene) and back.map_points.shape[0] == scene.map_points.shape[0] > 25_000
