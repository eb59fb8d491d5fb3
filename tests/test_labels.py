"""Frame-level meta-action labeler on a hand-built junction scene (arma.labels.synthetic)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from arma.labels import LabelConfig, MetaAction, label_config, label_meta_actions, long_interval_labels
from arma.labels.labeler import judged_frames
from arma.labels.lane_matching import build_lane_index, match_lanes
from arma.labels.runs import find_runs, suppress_short_runs
from arma.labels.synthetic import AGENTS, LC_FRAMES, STOP_FRAMES, maneuver_scene

M = MetaAction
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scene():
    return maneuver_scene().validate()


@pytest.fixture(scope="module")
def labels(scene):
    return label_meta_actions(scene)


def agent(name: str) -> int:
    return AGENTS.index(name)


def events(row: np.ndarray) -> list[tuple[int, int, int]]:
    """(class, start, end) of the runs of one agent's labels."""
    runs = find_runs(row[None])
    return list(zip(runs.value.tolist(), runs.start.tolist(), runs.end.tolist(), strict=True))


def test_codes():
    assert [int(m) for m in M] == [-1, 0, 1, 2, 3, 4, 5, 6, 7]
    from arma.labels import NUM_META_ACTIONS
    assert NUM_META_ACTIONS == 8


def test_yaml_mirrors_dataclass():
    yaml_cfg = label_config(OmegaConf.load(ROOT / "conf/labels/default.yaml"))
    assert yaml_cfg == LabelConfig()


def test_unknown_config_key_is_named():
    with pytest.raises(KeyError, match="labels.matching.nope"):
        label_config({"matching": {"nope": 1}})


def test_output_shape_and_dtype(scene, labels):
    assert labels.shape == (scene.num_agents, scene.num_steps) and labels.dtype == np.int8


def test_keep_lane(labels):
    assert (labels[agent("keep")] == M.KEEP_LANE).all()


@pytest.mark.parametrize("name,code", [("left_lc", M.LEFT_LANE_CHANGE), ("right_lc", M.RIGHT_LANE_CHANGE)])
def test_lane_change_covers_the_maneuver(labels, name, code):
    row = labels[agent(name)]
    assert events(row)[0][0] == M.KEEP_LANE and events(row)[-1][0] == M.KEEP_LANE
    (cls, start, end), = [e for e in events(row) if e[0] != M.KEEP_LANE]
    assert cls == code
    assert start <= LC_FRAMES[0] + 5 and end >= LC_FRAMES[1] - 5  # the whole S-curve, not the crossing
    assert (row[:LC_FRAMES[0] - 5] == M.KEEP_LANE).all() and (row[LC_FRAMES[1] + 5:] == M.KEEP_LANE).all()


@pytest.mark.parametrize("name,code,frames", [
    ("right_turn", M.TURN_RIGHT, (32, 45)), ("left_turn", M.TURN_LEFT, (32, 58)), ("u_turn", M.LEFT_U_TURN, (33, 52)),
])
def test_turns_through_junction_lanes(labels, name, code, frames):
    row = labels[agent(name)]
    maneuvers = [e for e in events(row) if e[0] != M.KEEP_LANE]
    assert [e[0] for e in maneuvers] == [code]
    assert (row[frames[0]:frames[1]] == code).all()
    assert (row[:20] == M.KEEP_LANE).all() and (row[-15:] == M.KEEP_LANE).all()


def test_stop(labels):
    row = labels[agent("stop")]
    assert [e[0] for e in events(row)] == [M.KEEP_LANE, M.STATIONARY, M.KEEP_LANE]
    assert (row[STOP_FRAMES[0] + 2:STOP_FRAMES[1] - 2] == M.STATIONARY).all()


def test_ignore_for_pedestrians_and_invalid_frames(scene, labels):
    assert (labels[agent("pedestrian")] == M.IGNORE).all()
    row = labels[agent("leaves")]
    assert (row[~scene.agent_valid[agent("leaves")]] == M.IGNORE).all()
    assert (row[scene.agent_valid[agent("leaves")]] == M.KEEP_LANE).all()


def test_track_with_a_gap(scene):
    gappy = dataclasses.replace(scene, agent_valid=scene.agent_valid.copy())
    gappy.agent_valid[agent("left_lc"), 5:8] = False
    row = label_meta_actions(gappy)[agent("left_lc")]
    assert (row[5:8] == M.IGNORE).all()
    assert (row[50] == M.LEFT_LANE_CHANGE) and (row[0:4] == M.KEEP_LANE).all()


def test_lane_matching_follows_junction_lanes(scene):
    cfg = LabelConfig().matching
    index = build_lane_index(scene, cfg)
    match = match_lanes(index, scene.agent_state, judged_frames(scene), cfg)
    lane_id = np.where(match.lane >= 0, scene.map_id[index.rows[np.maximum(match.lane, 0)]], -1)
    truth = scene.extras["sumo_lane_id"]
    for name in ("keep", "right_turn", "left_turn", "u_turn"):
        assert (lane_id[agent(name)] == truth[agent(name)]).mean() > 0.95, name
    assert (lane_id[agent("pedestrian")] == -1).all()
    left = agent("left_lc")
    assert np.abs(match.offset[left, :20]).max() < 0.2  # centred before the maneuver
    switch = int(np.flatnonzero(np.diff(lane_id[left]))[0]) + 1
    assert abs(switch - int(np.flatnonzero(scene.extras["sumo_lc_event"][left])[0])) <= 2


def test_flicker_suppression_merges_short_runs():
    row = np.array([[1] * 10 + [4] * 2 + [1] * 8 + [2] * 3 + [3] * 12 + [-1] * 2 + [0] * 1 + [-1] * 3], np.int8)
    out = suppress_short_runs(row, 5, protected=-1)[0]
    assert (out[:20] == 1).all()  # a 2-frame blip between equal neighbours vanishes
    assert (out[20:23] == 3).all()  # a short run takes the longer neighbour's label
    assert (out[35:37] == -1).all() and (out[-3:] == -1).all()  # IGNORE is never touched nor copied
    assert out[37] == 0  # no judged neighbour: kept


def test_min_duration_config(scene):
    short = label_meta_actions(scene, {"min_duration_frames": 1})
    long = label_meta_actions(scene, {"min_duration_frames": 28})
    assert (long[agent("right_turn")] == M.KEEP_LANE).all()  # the ~2.3 s turn is shorter than 2.8 s
    assert (short[agent("right_turn")] == M.TURN_RIGHT).any()


def test_long_interval_first_maneuver():
    t = 91
    rows = np.full((5, t), M.KEEP_LANE, np.int8)
    rows[0, 30:50] = M.LEFT_LANE_CHANGE
    rows[0, 60:80] = M.TURN_RIGHT
    rows[1, 0:20] = M.TURN_LEFT  # starts before the interval: not counted
    rows[2, 11:80] = M.STATIONARY
    rows[3, :] = M.IGNORE
    rows[4, 50:60] = M.STATIONARY
    out = long_interval_labels(rows)
    assert out.dtype == np.int8
    assert out.tolist() == [M.LEFT_LANE_CHANGE, M.KEEP_LANE, M.STATIONARY, M.IGNORE, M.KEEP_LANE]
    majority = long_interval_labels(rows, {"long_interval": {"rule": "majority"}})
    assert majority.tolist() == [M.KEEP_LANE, M.KEEP_LANE, M.STATIONARY, M.IGNORE, M.KEEP_LANE]
    late = long_interval_labels(rows, {"long_interval": {"start": 55, "end": 90}})
    assert late[0] == M.TURN_RIGHT


def test_long_interval_on_scene(labels):
    out = long_interval_labels(labels)
    assert out[agent("left_lc")] == M.LEFT_LANE_CHANGE and out[agent("u_turn")] == M.LEFT_U_TURN
    assert out[agent("pedestrian")] == M.IGNORE and out[agent("keep")] == M.KEEP_LANE


def test_long_interval_bad_config():
    with pytest.raises(ValueError, match="rule"):
        long_interval_labels(np.zeros((1, 91), np.int8), {"long_interval": {"rule": "mode"}})


def test_scene_without_lanes(scene):
    from arma.data.codes import MapType

    no_lanes = dataclasses.replace(scene, map_type=np.full_like(scene.map_type, MapType.ROAD_EDGE_BOUNDARY))
    labels = label_meta_actions(no_lanes)
    row = labels[agent("left_lc")]
    assert (row == M.KEEP_LANE).all()  # no lane binding: no lane change, curvature alone is too small
    assert (labels[agent("u_turn")] == M.LEFT_U_TURN).any()  # turns need no map
