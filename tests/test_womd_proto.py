"""The committed *_pb2.py are protoc's output for the committed .proto files, and match the WOMD format."""

from __future__ import annotations

from pathlib import Path

import pytest

from arma.data.womd.proto import map_pb2, scenario_pb2, sim_agents_submission_pb2
from arma.data.womd.proto.compile import PROTO_DIR, PROTOS, compile_protos, generated_name


def test_generated_code_is_in_step_with_the_protos(tmp_path: Path) -> None:
    """Fails (never skips) without protoc: a stale *_pb2.py must not pass unnoticed."""
    try:
        import grpc_tools  # noqa: F401
    except ImportError:
        pytest.fail("grpcio-tools is missing: install the test extra, `pip install -e '.[test]'`", pytrace=False)
    fresh = compile_protos(tmp_path)
    assert [p.name for p in fresh] == [generated_name(name) for name in PROTOS]
    for path in fresh:
        committed = PROTO_DIR / path.name
        assert committed.read_bytes() == path.read_bytes(), \
            f"{committed} is stale: run `python -m arma.data.womd.proto.compile`"


def _numbers(message: type) -> dict[str, int]:
    return {f.name: f.number for f in message.DESCRIPTOR.fields}


def test_field_numbers_of_the_published_format() -> None:
    assert _numbers(scenario_pb2.Scenario) == {
        "scenario_id": 5, "timestamps_seconds": 1, "current_time_index": 10, "tracks": 2,
        "dynamic_map_states": 7, "map_features": 8, "sdc_track_index": 6, "objects_of_interest": 4,
        "tracks_to_predict": 11}
    assert _numbers(scenario_pb2.ObjectState) == {
        "center_x": 2, "center_y": 3, "center_z": 4, "length": 5, "width": 6, "height": 7, "heading": 8,
        "velocity_x": 9, "velocity_y": 10, "valid": 11}
    assert _numbers(map_pb2.MapFeature) == {"id": 1, "lane": 3, "road_line": 4, "road_edge": 5,
                                            "stop_sign": 7, "crosswalk": 8, "speed_bump": 9, "driveway": 10}
    assert _numbers(map_pb2.LaneCenter) == {
        "speed_limit_mph": 1, "type": 2, "interpolating": 3, "polyline": 8, "entry_lanes": 9,
        "exit_lanes": 10, "left_boundaries": 13, "right_boundaries": 14, "left_neighbors": 11,
        "right_neighbors": 12}
    assert _numbers(map_pb2.TrafficSignalLaneState) == {"lane": 1, "state": 2, "stop_point": 3}
    assert _numbers(sim_agents_submission_pb2.SimulatedTrajectory) == {
        "center_x": 2, "center_y": 3, "center_z": 4, "heading": 5, "object_id": 6}
    assert scenario_pb2.Scenario.DESCRIPTOR.full_name == "waymo.open_dataset.Scenario"
    assert map_pb2.RoadLine.TYPE_PASSING_DOUBLE_YELLOW == 8
    assert map_pb2.TrafficSignalLaneState.LANE_STATE_FLASHING_CAUTION == 8
