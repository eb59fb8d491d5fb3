"""Validation of the labeler against SUMO-style ground truth (hand-made extras)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from arma.data.split import ShardWriter, shard_dir
from arma.labels import MetaAction
from arma.labels.synthetic import AGENTS, CONN_DIR, LC_FRAMES, maneuver_scene
from arma.labels.validation import compare, compare_labels, ground_truth_labels, main

M = MetaAction


def test_compare_labels_counts():
    gt = np.array([[1, 1, 2, 2, 2, 1, 1, 4, 4, 1],
                   [0, 0, 1, 1, 3, 3, 1, 1, -1, -1]], np.int8)
    pred = np.array([[1, 2, 2, 1, 1, 1, 1, 1, 1, 4],
                     [0, 1, 1, 1, 1, 1, 3, 3, -1, -1]], np.int8)
    rep = compare_labels([pred], [gt])
    conf = np.array(rep["confusion"])
    expected = np.zeros((8, 8), np.int64)  # rows GT, columns predicted; IGNORE frames left out
    for (g, p), n in {(1, 1): 5, (2, 2): 1, (0, 0): 1, (1, 2): 1, (2, 1): 2, (4, 1): 2, (1, 4): 1, (0, 1): 1,
                      (3, 1): 2, (1, 3): 2}.items():
        expected[g, p] = n
    assert np.array_equal(conf, expected) and rep["frame_accuracy"] == 7 / 18
    llc, tl, rlc = (rep["events"][k] for k in ("left_lane_change", "turn_left", "right_lane_change"))
    assert (llc["pred_events"], llc["tp"], llc["gt_events"], llc["recalled"]) == (1, 1, 1, 1)
    assert (tl["pred_events"], tl["tp"], tl["gt_events"], tl["recalled"]) == (1, 0, 1, 0)
    assert (rlc["precision"], rlc["recall"]) == (0.0, 0.0)  # adjacent, not overlapping
    assert rep["events"]["right_u_turn"]["precision"] is None


def test_min_overlap_and_dont_care():
    gt = np.array([[1, 4, 4, 4, 1, -1, -1, 1]], np.int8)
    pred = np.array([[1, 1, 1, 4, 4, 4, 4, 1]], np.int8)
    assert compare_labels([pred], [gt], min_overlap=1)["events"]["turn_left"]["tp"] == 1
    assert compare_labels([pred], [gt], min_overlap=2)["events"]["turn_left"]["pred_events"] == 0  # don't care
    gt2 = np.array([[1, 4, 4, 4, 1, 1, 1, 1]], np.int8)
    assert compare_labels([pred], [gt2], min_overlap=2)["events"]["turn_left"]["pred_events"] == 1


def test_stationary_inside_a_turn_is_one_event():
    gt = np.array([[1, 4, 4, 0, 0, 4, 4, 1]], np.int8)
    pred = np.array([[1, 1, 1, 0, 0, 4, 4, 1]], np.int8)
    assert compare_labels([pred], [gt])["events"]["turn_left"]["gt_events"] == 1
    assert compare_labels([pred], [gt], bridge_stationary=False)["events"]["turn_left"]["recall"] == 0.5


def test_ground_truth_from_extras():
    scene = maneuver_scene()
    gt = ground_truth_labels(scene)
    a = {name: i for i, name in enumerate(AGENTS)}
    assert (gt[a["left_lc"], LC_FRAMES[0]:LC_FRAMES[1] + 1] == M.LEFT_LANE_CHANGE).all()
    assert (gt[a["right_lc"], LC_FRAMES[0]:LC_FRAMES[1] + 1] == M.RIGHT_LANE_CHANGE).all()
    on_junction = scene.extras["sumo_conn_dir"][a["u_turn"]] == CONN_DIR["J_U"]
    assert (gt[a["u_turn"], on_junction] == M.LEFT_U_TURN).all()
    assert (gt[a["right_turn"]] == M.TURN_RIGHT).sum() == (scene.extras["sumo_conn_dir"][a["right_turn"]] == 3).sum()
    assert (gt[a["pedestrian"]] == M.IGNORE).all()
    assert (gt[a["stop"], 45:65] == M.STATIONARY).all()


def test_lane_change_event_without_maneuver_span():
    scene = maneuver_scene()
    scene.extras["sumo_lc_maneuver"] = np.zeros_like(scene.extras["sumo_lc_maneuver"])
    gt = ground_truth_labels(scene, {"validation": {"gt_lc_event_half_frames": 4}})
    row = gt[AGENTS.index("left_lc")]
    switch = int(np.flatnonzero(scene.extras["sumo_lc_event"][AGENTS.index("left_lc")])[0])
    assert (row == M.LEFT_LANE_CHANGE).sum() == 9 and row[switch] == M.LEFT_LANE_CHANGE


def test_lane_change_piece_cut_off_by_a_turn_is_dont_care():
    scene = maneuver_scene()
    i = AGENTS.index("right_turn")
    passage = np.flatnonzero(scene.extras["sumo_conn_dir"][i])  # the junction lane of the right turn
    before, after = slice(passage[0] - 12, passage[0]), slice(passage[-1] + 1, passage[-1] + 13)
    scene.extras["sumo_lc_maneuver"][i, passage[0] - 12:passage[-1] + 13] = -1  # one span across the junction
    scene.extras["sumo_lc_event"][i, passage[0] - 6] = -1  # SUMO's switch before it
    gt = ground_truth_labels(scene)
    assert (gt[i, before] == M.RIGHT_LANE_CHANGE).all() and (gt[i, passage] == M.TURN_RIGHT).all()
    assert (gt[i, after] == M.IGNORE).all()  # the stub past the junction holds no switch
    kept = ground_truth_labels(scene, {"validation": {"gt_ignore_lc_pieces": False}})
    assert (kept[i, after] == M.RIGHT_LANE_CHANGE).all()


def test_straight_passage_inside_a_lane_change_stays_lane_change():
    scene = maneuver_scene()
    i = AGENTS.index("left_lc")
    scene.extras["sumo_conn_dir"][i, LC_FRAMES[0] + 5:LC_FRAMES[0] + 15] = CONN_DIR["J_S0"]  # a straight junction
    gt = ground_truth_labels(scene)
    assert (gt[i, LC_FRAMES[0]:LC_FRAMES[1] + 1] == M.LEFT_LANE_CHANGE).all()


def test_compare_on_the_maneuver_scene():
    rep = compare([maneuver_scene()])
    for name in ("left_lane_change", "right_lane_change", "turn_left", "turn_right", "left_u_turn", "stationary"):
        e = rep["events"][name]
        assert e["gt_events"] == 1 and e["precision"] == 1.0 and e["recall"] == 1.0, name
    assert rep["frame_accuracy"] > 0.9
    assert rep["bad_input"] == {"scenes_without_lanes": 0, "vehicles_without_lane": 0, "vehicle_frames_without_lane": 0}


def test_scene_without_lanes_is_counted():
    import dataclasses

    from arma.data.codes import MapType

    scene = maneuver_scene()
    rep = compare([dataclasses.replace(scene, map_type=np.full_like(scene.map_type, MapType.ROAD_EDGE_BOUNDARY))])
    vehicles = int((scene.agent_type == 1).sum())  # every vehicle, none bound to a lane
    assert rep["bad_input"]["scenes_without_lanes"] == 1 and rep["bad_input"]["vehicles_without_lane"] == vehicles


def test_missing_extras_is_a_clear_error():
    scene = maneuver_scene()
    scene.extras.clear()
    with pytest.raises(KeyError, match="labels-maneuvers"):
        ground_truth_labels(scene)


def scored_split(root: Path) -> Path:
    """A one-scene split of the maneuver scene under ``root`` scored by the CLI; the report's path."""
    writer = ShardWriter(shard_dir(root / "val", 0))
    writer.write(maneuver_scene())
    writer.commit({})
    out = root / "report.json"
    main([str(root / "val"), "--out", str(out)])
    return out


def test_cli(tmp_path, capsys):
    out = scored_split(tmp_path)
    printed = capsys.readouterr().out
    assert "confusion" in printed and "left_lane_change" in printed
    assert json.loads(out.read_text())[str(tmp_path / "val")]["events"]["left_u_turn"]["recall"] == 1.0


def test_generated_network_kind_is_scored(tmp_path, capsys):
    """A tiny spider network (60 deg junctions) through the real netgenerate / SUMO / scene pipeline and the CLI."""
    from arma.labels.network_kinds import default_data_config, generate_kind

    d = default_data_config()
    d.sim.duration, d.window.warmup, d.window.stride = 40.0, 25.0, 5.0
    stats = generate_kind("spider", tmp_path / "spider", 1, seed=3, data_cfg=d)
    assert stats[0]["scenes"] > 0 and stats[0]["kind"] == "spider" and "--spider" in stats[0]["netgenerate"]
    assert generate_kind("spider", tmp_path / "spider", 1, seed=3, data_cfg=d)[0]["reused"]
    reports = main([str(tmp_path / "spider"), "--out", str(tmp_path / "r.json")])
    rep = reports[str(tmp_path / "spider")]
    assert rep["scenes"] == stats[0]["scenes"] and rep["frame_accuracy"] > 0.8
    assert rep["bad_input"]["scenes_without_lanes"] == 0
    assert "== " in capsys.readouterr().out


def test_tables_script_writes_the_readme_tables(tmp_path, capsys):
    import runpy

    report = scored_split(tmp_path)
    capsys.readouterr()
    tables = runpy.run_path(str(Path(__file__).resolve().parents[1] / "scripts" / "label_validation_tables.py"))
    tables["main"]([str(report), "--before", str(report)])
    printed = capsys.readouterr().out
    assert "**default** (1 scenes; frame accuracy" in printed
    assert "| left lane change | 1 | 1.000 | 1.000 | 1.000 | 1.000 |" in printed
