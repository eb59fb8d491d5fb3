"""Frame-level meta-action labeler on a hand-built junction scene (arma.labels.synthetic)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from arma.data.scene import IdLists
from arma.labels import LabelConfig, MetaAction, label_config, label_meta_actions, long_interval_labels
from arma.labels.features import Kinematics
from arma.labels.labeler import judged_frames
from arma.labels.lane_changes import lane_change_over_turn
from arma.labels.lane_matching import LaneMatch, build_lane_index, match_lanes
from arma.labels.runs import find_runs, suppress_short_runs
from arma.labels.synthetic import AGENTS, LC_FRAMES, STOP_FRAMES, along, arc, line, maneuver_scene, track_scene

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


def maneuvers(row: np.ndarray) -> list[int]:
    """Classes of the runs of one agent's labels other than keep lane."""
    return [c for c, _, _ in events(row) if c != M.KEEP_LANE]


def two_arc_turn() -> tuple[dict[str, np.ndarray], np.ndarray]:
    """A 40 deg left turn in two 20 deg arcs (radius 15 m) with an 8 m straight between them, at 6 m/s."""
    r, a = 15.0, np.radians(20.0)
    first = arc((0.0, r), r, -np.pi / 2, -np.pi / 2 + a)
    d = np.array([np.cos(a), np.sin(a)])
    mid = line(tuple(first[-1]), tuple(first[-1] + 8.0 * d))
    c2 = mid[-1] + r * np.array([-np.sin(a), np.cos(a)])
    second = arc(tuple(c2), r, -np.pi / 2 + a, -np.pi / 2 + 2 * a)
    out = np.array([np.cos(2 * a), np.sin(2 * a)])
    lanes = {"in": line((-200.0, 0.0), (0.0, 0.0)), "turn": np.concatenate([first, mid[1:], second[1:]]),
             "out": line(tuple(second[-1]), tuple(second[-1] + 200.0 * out))}
    xy, _, _ = along([lanes["in"], lanes["turn"], lanes["out"]], 200.0 - 6.0 * 4.0 + 6.0 * 0.1 * np.arange(91))
    return lanes, xy


def test_two_arc_turn_is_one_turn():
    lanes, xy = two_arc_turn()
    scene = track_scene(lanes, xy, exits={"in": ["turn"], "turn": ["out"]})
    assert maneuvers(label_meta_actions(scene)[0]) == [M.TURN_LEFT]
    assert maneuvers(label_meta_actions(scene, {"turn_merge_gap_m": 0.0})[0]) == []  # two 20 deg runs


def parallel_lanes(gap: float) -> dict[str, np.ndarray]:
    return {"A": line((-100.0, 0.0), (300.0, 0.0)), "B": line((-100.0, gap), (300.0, gap))}


def lateral_track(shift: float, t0: int, t1: int, v: float = 10.0) -> np.ndarray:
    """Eastbound at ``v`` m/s, moving ``shift`` m to the left over frames t0..t1 (smooth), [91, 2]."""
    t = np.arange(91, dtype=np.float64)
    tau = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return np.stack([v * 0.1 * t, shift * 0.5 * (1.0 - np.cos(np.pi * tau))], axis=1)


@pytest.mark.parametrize("case,shift,frames", [("cut by the window end", 1.9, (60, 95)),
                                                ("ending straddling the boundary", 1.9, (20, 50))])
def test_lane_change_without_a_lane_switch(case, shift, frames):
    scene = track_scene(parallel_lanes(4.0), lateral_track(shift, *frames), lefts={"A": ["B"]})
    match = match_lanes(build_lane_index(scene, LabelConfig().matching), scene.agent_state, scene.agent_valid,
                        LabelConfig().matching)
    assert (match.lane[0] == match.lane[0, 0]).all(), case  # the centre never crosses: the bound lane stays
    assert maneuvers(label_meta_actions(scene)[0]) == [M.LEFT_LANE_CHANGE], case


def test_sublane_move_stays_keep_lane():
    scene = track_scene(parallel_lanes(3.5), lateral_track(1.2, 20, 50), lefts={"A": ["B"]})
    assert maneuvers(label_meta_actions(scene)[0]) == []


def uturn_lanes(r: float = 3.5) -> dict[str, np.ndarray]:
    return {"east": line((-200.0, 0.0), (0.0, 0.0)), "u": arc((0.0, r), r, -np.pi / 2, np.pi / 2, 40),
            "west": line((0.0, 2 * r), (-200.0, 2 * r))}


@pytest.mark.parametrize("cut", ["end", "start"])
def test_uturn_cut_by_the_window(cut):
    lanes = uturn_lanes()
    v, visible = 4.0, np.radians(120.0)
    if cut == "end":  # the window ends 120 deg into the turnaround
        s = 200.0 + visible * 3.5 - v * 0.1 * np.arange(91)[::-1]
    else:  # it starts 60 deg into it: 120 deg of it visible
        s = 200.0 + (np.pi - visible) * 3.5 + v * 0.1 * np.arange(91)
    xy, _, _ = along([lanes["east"], lanes["u"], lanes["west"]], s)
    scene = track_scene(lanes, xy, exits={"east": ["u"], "u": ["west"]})
    labels = label_meta_actions(scene)[0]
    assert maneuvers(labels) == [M.LEFT_U_TURN], (cut, events(labels))
    assert maneuvers(label_meta_actions(scene, {"uturn_cut_min_deg": 179.0})[0]) == [M.TURN_LEFT]
    kept = "east" if cut == "end" else "west"  # no lane of opposite direction where it would land: a left turn
    scene = track_scene({kept: lanes[kept]}, xy)
    assert maneuvers(label_meta_actions(scene)[0]) == [M.TURN_LEFT], cut


def _lane_change_into_turn(turned_deg: float, turn_code: int = M.TURN_LEFT):
    """One agent: a left lane change on frames 10..30 whose last 10 frames lie inside a turn stretch (20..50),
    bound to a straight lane until frame 30, then to a junction lane that turns ``turned_deg`` by frame 50."""
    t = 60
    lane_change = np.full((1, t), M.KEEP_LANE, np.int8)
    lane_change[0, 10:30] = M.LEFT_LANE_CHANGE
    turn = np.full((1, t), M.KEEP_LANE, np.int8)
    turn[0, 20:50] = turn_code
    turned = np.radians(turned_deg) * np.clip((np.arange(t) - 30) / 20.0, 0.0, 1.0)  # [T]
    match = LaneMatch(lane=np.where(np.arange(t) < 30, 0, 1)[None], offset=np.zeros((1, t)),
                      lane_heading=turned[None])
    zeros = np.zeros((1, t))
    kin = Kinematics(velocity=np.zeros((1, t, 2)), curvature=zeros, moving=np.ones((1, t), bool),
                     heading=turned[None] + np.radians(5.0) * (np.arange(t)[None] >= 20), mean_speed=zeros + 8.0,
                     mean_step=zeros + 0.8, path=zeros, xy=np.zeros((1, t, 2)), speed=zeros + 8.0)
    return lane_change, turn, match, kin


def test_lane_change_keeps_its_frames_at_the_start_of_a_turn():
    cfg = LabelConfig()
    over = lane_change_over_turn(*_lane_change_into_turn(90.0), cfg)[0]
    assert np.flatnonzero(over).tolist() == list(range(20, 30))  # the lane change's frames on the straight lane
    assert not lane_change_over_turn(*_lane_change_into_turn(30.0), cfg).any()  # the rest would be no turn
    assert not lane_change_over_turn(*_lane_change_into_turn(170.0, M.LEFT_U_TURN), cfg).any()


def test_brief_stop_is_a_stationary_event():
    """A car that halts for two frames at a stop line (the window mean stays above eps_v) stands for 0.5 s."""
    speed = np.minimum(np.abs(np.arange(91) - 45.5) * 0.4 - 0.2, 8.0).clip(0.0)  # 0 on frames 45, 46
    xy = np.stack([np.cumsum(speed) * 0.1, np.zeros(91)], axis=1)
    scene = track_scene(parallel_lanes(3.5), xy, heading=np.zeros(91))
    stops = [(s, e) for c, s, e in events(label_meta_actions(scene)[0]) if c == M.STATIONARY]
    assert len(stops) == 1 and stops[0][1] - stops[0][0] == LabelConfig().min_duration_frames
    assert stops[0][0] <= 45 and stops[0][1] >= 47


def test_creeping_is_not_stationary():
    """The stationary speed and per-frame displacement thresholds agree at 10 Hz: 0.5 m/s moves, 0.2 m/s stands."""
    cfg = LabelConfig()
    assert cfg.eps_s == pytest.approx(cfg.eps_v * 0.1)
    for speed, code in ((0.5, M.KEEP_LANE), (0.2, M.STATIONARY)):
        xy = np.stack([speed * 0.1 * np.arange(91), np.zeros(91)], axis=1)
        scene = track_scene(parallel_lanes(3.5), xy, heading=np.zeros(91))
        assert (label_meta_actions(scene)[0] == code).all(), speed


def test_cache_key_follows_the_labeler_version(monkeypatch):
    from arma.labels import labeler
    from arma.preprocess.cache import cache_key

    cfg = OmegaConf.create({g: OmegaConf.load(ROOT / f"conf/{g}/{f}.yaml") for g, f in
                            (("tokens", "ctra"), ("labels", "default"), ("preprocess", "default"))})
    key = cache_key(cfg)
    monkeypatch.setattr(labeler, "LABELER_VERSION", labeler.LABELER_VERSION + 1)
    assert cache_key(cfg) != key


def test_bad_input_is_labelled_and_counted(scene):
    from arma.data.codes import MapType
    from arma.labels import label_scene

    no_lanes = dataclasses.replace(scene, map_type=np.full_like(scene.map_type, MapType.ROAD_EDGE_BOUNDARY))
    empty_map = dataclasses.replace(scene, map_points=np.zeros((0, 3), np.float32),
                                    map_offsets=np.zeros(1, np.int64), map_id=np.zeros(0, np.int64),
                                    map_type=np.zeros(0, np.int16), map_speed_limit=np.zeros(0, np.float32),
                                    **{k: IdLists.empty(0) for k in ("map_entry", "map_exit", "map_left", "map_right",
                                                                     "map_stop_lanes")})
    vehicles = int((scene.agent_type == 1).sum())
    for bare in (no_lanes, empty_map):
        result = label_scene(bare)
        counts = result.counts()
        assert counts["scenes_without_lanes"] == 1 and counts["vehicles_without_lane"] == vehicles
        assert counts["vehicle_frames_without_lane"] == int(judged_frames(bare).sum())
        lc = (result.labels == M.LEFT_LANE_CHANGE) | (result.labels == M.RIGHT_LANE_CHANGE)
        assert not lc.any() and (result.labels[agent("keep")] == M.KEEP_LANE).all()
    far = dataclasses.replace(scene, agent_state=scene.agent_state.copy())
    far.agent_state[agent("keep"), :, 1] += 50.0  # 50 m beside every lane
    result = label_scene(far)
    assert result.counts() == {"scenes_without_lanes": 0, "vehicles_without_lane": 1, "vehicle_frames_without_lane": 91}
    assert (result.labels[agent("keep")] == M.KEEP_LANE).all()
