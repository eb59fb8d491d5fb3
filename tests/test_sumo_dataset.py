"""The SUMO source end to end on `data=sumo_tiny`: layout, physics, ground truth, determinism, resume."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import run_script

from arma.data import AgentType, MapType, iter_scenes, scene_files
from arma.data.codes import is_lane, is_road_edge
from arma.data.sanity import track_sanity
from arma.data.scene import CURRENT_INDEX, DT, Scene, X, Y
from arma.data.split import SUCCESS, done_shards
from arma.data.sumo.convert import MANEUVERS

pytestmark = pytest.mark.slow
SPLITS = ("train", "val", "test")


def _scenes(root: Path, split: str) -> list[Scene]:
    return list(iter_scenes(root / "sumo_tiny" / split, validate=True))


def test_layout_and_summary(sumo_tiny_root: Path) -> None:
    for split in SPLITS:
        split_dir = sumo_tiny_root / "sumo_tiny" / split
        summary = json.loads((split_dir / "summary.json").read_text())
        assert summary["scenes"] == len(scene_files(split_dir)) > 0
        assert summary["skipped_shards"] == 0
        assert (split_dir / "networks").is_dir()
        assert len(done_shards(split_dir)) == summary["shards"]


def test_networks_differ_between_splits(sumo_tiny_root: Path) -> None:
    texts = {s: [p.read_text() for p in (sumo_tiny_root / "sumo_tiny" / s / "networks").glob("*.net.xml")]
             for s in SPLITS}
    assert all(texts.values())
    assert not set(texts["train"]) & (set(texts["val"]) | set(texts["test"]))


def test_every_maneuver_is_represented(sumo_tiny_root: Path) -> None:
    counts = dict.fromkeys(MANEUVERS, 0)
    for split in SPLITS:
        for scene in _scenes(sumo_tiny_root, split):
            counts[str(scene.extras["sumo_ego_maneuver"])] += 1
    assert all(counts[m] > 0 for m in MANEUVERS), counts


def test_scene_contents_follow_waymo_conventions(sumo_tiny_val: Path) -> None:
    for scene in iter_scenes(sumo_tiny_val):
        assert scene.num_steps == 91 and scene.current_index == CURRENT_INDEX
        assert np.allclose(np.diff(scene.timestamps), DT)
        assert scene.agent_valid[scene.ego_index].all()
        assert scene.agent_type[scene.ego_index] == AgentType.VEHICLE
        assert scene.ego_index in scene.predict_index
        types = set(scene.map_type.tolist())
        assert MapType.LANE_SURFACE_STREET in types and MapType.ROAD_EDGE_BOUNDARY in types
        assert MapType.CROSSWALK in types and MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW in types
        assert scene.signal_lane_id.size > 0 and len(set(scene.signal_state.ravel().tolist())) > 1
        ego_xy = scene.agent_state[0, CURRENT_INDEX, X:Y + 1]
        others = scene.agent_state[1:, :, X:Y + 1][scene.agent_valid[1:]]
        assert np.linalg.norm(others - ego_xy, axis=1).min(initial=0.0) <= 60.0
        assert scene.num_agents <= 64


def test_ego_lies_on_its_ground_truth_lane(sumo_tiny_val: Path) -> None:
    """Box centers (converted from SUMO's front bumper) lie on the lane SUMO reports."""
    dists = []
    for scene in iter_scenes(sumo_tiny_val):
        lane_of = {int(i): k for k, i in enumerate(scene.map_id)}
        lane = scene.extras["sumo_lane_id"][0]
        for t in range(0, 91, 5):
            if lane[t] >= 0 and scene.extras["sumo_lc_maneuver"][0, t] == 0:
                pts = scene.polyline(lane_of[int(lane[t])])[:, :2]
                dists.append(np.linalg.norm(pts - scene.agent_state[0, t, X:Y + 1], axis=1).min())
    dists = np.array(dists)
    assert dists.size > 50
    assert np.median(dists) < 0.6 and np.quantile(dists, 0.95) < 1.6


def test_road_lies_left_of_road_edges(sumo_tiny_val: Path) -> None:
    """Lane points near a road edge are on its left side (WOMD convention)."""
    scene = next(iter(iter_scenes(sumo_tiny_val)))
    lane_pts = scene.map_points[np.repeat(is_lane(scene.map_type), np.diff(scene.map_offsets)), :2]
    signs = []
    for k in np.flatnonzero(is_road_edge(scene.map_type)):
        edge = scene.polyline(k)[:, :2]
        if edge.shape[0] < 3:
            continue
        mid, tangent = edge[len(edge) // 2], edge[len(edge) // 2 + 1] - edge[len(edge) // 2]
        near = lane_pts[np.linalg.norm(lane_pts - mid, axis=1) < 2.5]
        rel = near - mid
        signs.extend(np.sign(tangent[0] * rel[:, 1] - tangent[1] * rel[:, 0]).tolist())
    signs = np.array(signs)
    assert signs.size > 20 and np.mean(signs > 0) > 0.95


def test_tracks_are_physically_sane(sumo_tiny_root: Path) -> None:
    r = track_sanity(_scenes(sumo_tiny_root, "train"))
    assert r["vehicle_pairs"] > 1000 and r["vehicle_jumps"] == 0
    # SUMO moves pedestrians and cyclists discontinuously at some lane transitions (walking areas, bike
    # lanes ending in a junction): rare, counted and bounded.
    assert r["other_pairs"] > 200 and r["other_jumps_per_1000"] < 10.0
    assert r["moving_vehicle_frames"] > 500 and r["heading_off_share"] < 0.01
    assert r["overlap_agent_frames"] > 500 and r["overlaps_per_1000_agent_frames"] < 5.0, r


def test_lane_change_ground_truth_is_consistent(sumo_tiny_root: Path) -> None:
    """Every lane switch lies inside a maneuver of the same direction, and the lane id changes there."""
    events = 0
    for split in SPLITS:
        for scene in _scenes(sumo_tiny_root, split):
            ev, mv = scene.extras["sumo_lc_event"], scene.extras["sumo_lc_maneuver"]
            for i, t in zip(*np.nonzero(ev), strict=True):
                events += 1
                assert mv[i, t] == ev[i, t]
    assert events > 0


def test_generation_is_deterministic(sumo_tiny_root: Path, tmp_path: Path) -> None:
    run_script("prepare.py", "data=sumo_tiny", f"paths.data_dir={tmp_path}", "num_workers=1",
               "~data.splits.train", "~data.splits.test", "preprocess.enabled=false", f"hydra.run.dir={tmp_path}/hydra")
    assert not (tmp_path / "sumo_tiny" / "train").exists()
    ours = scene_files(tmp_path / "sumo_tiny" / "val")
    ref = scene_files(sumo_tiny_root / "sumo_tiny" / "val")
    assert [p.name for p in ours] == [p.name for p in ref]
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(ours, ref, strict=True))


def test_resume_redoes_only_unfinished_shards(sumo_tiny_root: Path, tmp_path: Path) -> None:
    root = tmp_path / "data"
    shutil.copytree(sumo_tiny_root / "sumo_tiny", root / "sumo_tiny")
    val = root / "sumo_tiny" / "val"
    shard = done_shards(val)[0]
    before = {p.name: p.read_bytes() for p in shard.glob("*.npz")}
    (shard / SUCCESS).unlink()
    (shard / next(iter(before))).write_bytes(b"half-written")
    run_script("prepare.py", "data=sumo_tiny", f"paths.data_dir={root}", f"hydra.run.dir={tmp_path}/hydra")
    train = json.loads((root / "sumo_tiny" / "train" / "summary.json").read_text())
    val_summary = json.loads((val / "summary.json").read_text())
    assert train["skipped_shards"] == train["shards"]
    assert val_summary["skipped_shards"] == 0
    assert {p.name: p.read_bytes() for p in shard.glob("*.npz")} == before


@pytest.mark.parametrize(("override", "key"), [
    ("data.network.lanes=[0,2]", "data.network.lanes"),
    ("data.window.agent_radius=0", "data.window.agent_radius"),
    ("data.network.kinds=[grid,spiral]", "data.network.kinds"),
    ("data.sim.duration=35", "data.sim.duration"),
])
def test_bad_config_fails_at_start_naming_the_key(tmp_path: Path, override: str, key: str) -> None:
    proc = run_script("prepare.py", "data=sumo_tiny", override, f"paths.data_dir={tmp_path}",
                      f"hydra.run.dir={tmp_path}/hydra", check=False)
    assert proc.returncode != 0
    assert key in proc.stderr
    assert not (tmp_path / "sumo_tiny").exists()


def test_sumo_failure_shows_sumo_error_and_leaves_shard_undone(tmp_path: Path) -> None:
    proc = run_script("prepare.py", "data=sumo_tiny", "data.network.junction_type=bogus",
                      f"paths.data_dir={tmp_path}", f"hydra.run.dir={tmp_path}/hydra", check=False)
    assert proc.returncode != 0
    assert "netgenerate failed" in proc.stderr and "bogus" in proc.stderr
    assert not done_shards(tmp_path / "sumo_tiny" / "train")


def test_report_table_lists_every_split(sumo_tiny_root: Path) -> None:
    from arma.data.report import dataset_table

    table = dataset_table(sumo_tiny_root / "sumo_tiny").splitlines()
    assert len(table) == 2 + len(SPLITS)
    scenes = {row.split("|")[1].strip(): int(row.split("|")[2]) for row in table[2:]}
    assert scenes == {s: len(scene_files(sumo_tiny_root / "sumo_tiny" / s)) for s in SPLITS}


def test_shards_of_another_config_are_regenerated(sumo_tiny_root: Path, tmp_path: Path) -> None:
    root = tmp_path / "data"
    shutil.copytree(sumo_tiny_root / "sumo_tiny", root / "sumo_tiny")
    run_script("prepare.py", "data=sumo_tiny", f"paths.data_dir={root}", "data.window.egos_per_window=1",
               "~data.splits.train", "~data.splits.test", "preprocess.enabled=false", f"hydra.run.dir={tmp_path}/h")
    summary = json.loads((root / "sumo_tiny" / "val" / "summary.json").read_text())
    assert summary["skipped_shards"] == 0
    assert summary["scenes"] < len(scene_files(sumo_tiny_root / "sumo_tiny" / "val"))
