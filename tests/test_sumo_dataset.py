"""The SUMO source end to end on `data=sumo_tiny`: layout, physics, ground truth, determinism, resume."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from itertools import combinations, groupby
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers import run_script
from omegaconf import DictConfig, OmegaConf

from arma.data import AgentType, MapType, iter_scenes, scene_files
from arma.data.codes import is_lane, is_road_edge
from arma.data.sanity import track_sanity
from arma.data.scene import CURRENT_INDEX, DT, HEADING, LENGTH, NUM_STEPS, VX, VY, Scene, X, Y
from arma.data.split import SUCCESS, done_shards, read_shard_summary
from arma.data.sumo import prepare as sumo_prepare
from arma.data.sumo.convert import MANEUVERS, SceneBuilder
from arma.data.sumo.demand import PEDESTRIAN_TYPE
from arma.data.sumo.prepare import NetworkSpec, ShardJob

pytestmark = pytest.mark.slow
SPLITS = ("train", "val", "test")
SMALL_MAX_AGENTS = 8  # the in-process shard keeps fewer agents than the tiny scenes hold, so the cap bites


def _scenes(root: Path, split: str) -> list[Scene]:
    return list(iter_scenes(root / "sumo_tiny" / split, validate=True))


def _data_config(split_dir: Path) -> DictConfig:
    """The `data` config a split's first shard was generated with (recorded in its summary)."""
    return OmegaConf.create(read_shard_summary(done_shards(split_dir)[0])["stats"]["data_config"])


def _track_distance(scene: Scene) -> np.ndarray:
    """Closest approach of every agent's valid track to the ego's current position, [N] (ego: 0)."""
    ego_xy = scene.agent_state[scene.ego_index, CURRENT_INDEX, X:Y + 1]
    d = np.linalg.norm(scene.agent_state[:, :, X:Y + 1] - ego_xy, axis=-1)
    return np.where(scene.agent_valid, d, np.inf).min(axis=1)


def _route_distance(points: np.ndarray, scene: Scene) -> np.ndarray:
    """Distance of ``points`` [P, 2] to the ego's route sampled every 10 frames (the map rule), [P]."""
    route = scene.agent_state[scene.ego_index, ::10, X:Y + 1].astype(np.float64)
    return np.linalg.norm(points[:, None, :2].astype(np.float64) - route[None], axis=-1).min(axis=1)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


@dataclass
class ShardRun:
    """One shard generated in-process, with what the written scenes cannot show."""

    builder: SceneBuilder  # its log (every row of the simulation) and the whole network's map
    fcd: dict[str, np.ndarray]  # SUMO's raw FCD rows: id, type, frame, x, y (front bumper), angle, centre [R, 2]
    window: DictConfig
    scenes: list[Scene]


def _read_raw_fcd(path: Path) -> dict[str, np.ndarray]:
    table = pq.read_table(path)
    cols = {n.split("_", 1)[1] if n.startswith(("vehicle_", "person_")) else n: table[n].to_numpy(zero_copy_only=False)
            for n in table.column_names}
    ok = np.array([i is not None for i in cols["id"]])
    return {"id": cols["id"][ok].astype(np.str_), "type": cols["type"][ok].astype(np.str_),
            "frame": np.rint(cols["timestep_time"][ok].astype(float) / DT).astype(np.int64),
            **{k: cols[k][ok].astype(np.float64) for k in ("x", "y", "angle")}}


@pytest.fixture(scope="module")
def val_shard_run(sumo_tiny_val: Path, tmp_path_factory: pytest.TempPathFactory) -> ShardRun:
    """The val shard re-run through `run_shard` with `max_agents` lowered, keeping SUMO's FCD and the builder."""
    stats = read_shard_summary(done_shards(sumo_tiny_val)[0])["stats"]
    data = OmegaConf.create(stats["data_config"])
    data.window.max_agents = SMALL_MAX_AGENTS
    out = tmp_path_factory.mktemp("shard-run")
    kept: dict[str, Any] = {}

    def spy(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            kept[name] = fn(*args, **kwargs)
            if name == "log":  # args: net, routes, work_dir, ...; the work dir is deleted after the shard
                shutil.copyfile(Path(args[2]) / "fcd.parquet", out / "fcd.parquet")
            return kept[name]
        return wrapper

    job = ShardJob("val", 0, str(out / "val"), NetworkSpec(**stats["network_spec"]), stats["sim_seed"],
                   OmegaConf.to_yaml(data), overwrite=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sumo_prepare, "run_simulation", spy("log", sumo_prepare.run_simulation))
        mp.setattr(sumo_prepare, "SceneBuilder", spy("builder", sumo_prepare.SceneBuilder))
        sumo_prepare.run_shard(job)
    fcd = _read_raw_fcd(out / "fcd.parquet")
    length = {vt.id: vt.length for vt in data.demand.vehicle_types} | {PEDESTRIAN_TYPE: data.demand.pedestrian.length}
    half = np.array([length[v] for v in fcd["type"].tolist()]) / 2
    heading = np.radians(fcd["angle"])  # navigational: 0 = north, clockwise
    fcd["centre"] = np.stack([fcd["x"] - half * np.sin(heading), fcd["y"] - half * np.cos(heading)], axis=1)
    return ShardRun(kept["builder"], fcd, data.window, list(iter_scenes(out / "val", validate=True)))


def test_layout_and_summary(sumo_tiny_root: Path) -> None:
    for split in SPLITS:
        split_dir = sumo_tiny_root / "sumo_tiny" / split
        summary = json.loads((split_dir / "summary.json").read_text())
        assert summary["scenes"] == len(scene_files(split_dir)) > 0
        assert summary["skipped_shards"] == 0
        assert (split_dir / "networks").is_dir()
        assert len(done_shards(split_dir)) == summary["shards"]


def _geometry(net_xml: Path) -> frozenset[tuple[str, ...]]:
    """Junction positions and outlines and lane shapes of a network (not its header, paths or signal plans)."""
    root = ET.parse(net_xml).getroot()
    return frozenset({("junction", j.get("x", ""), j.get("y", ""), j.get("shape", "")) for j in root.iter("junction")}
                     | {("lane", ln.get("shape", "")) for ln in root.iter("lane")})


def test_networks_differ_between_splits(sumo_tiny_root: Path) -> None:
    geometry = {s: [_geometry(p) for p in sorted((sumo_tiny_root / "sumo_tiny" / s / "networks").glob("*.net.xml"))]
                for s in SPLITS}
    assert all(geometry.values()) and all(len(g) > 20 for nets in geometry.values() for g in nets)
    for a, b in combinations(SPLITS, 2):
        assert all(ga != gb for ga in geometry[a] for gb in geometry[b]), (a, b)


def test_every_maneuver_is_represented_and_balanced(sumo_tiny_root: Path, val_shard_run: ShardRun) -> None:
    """Each pick takes, of the categories still available in its window, the one with the fewest scenes so far in
    its shard (ties: rarest first). Replayed exactly on the in-process shard (every window's candidates known), and
    on every shard from its scenes alone (a category picked later in a window was available before)."""
    total = dict.fromkeys(MANEUVERS, 0)
    for split in SPLITS:
        for shard in done_shards(sumo_tiny_root / "sumo_tiny" / split):
            summary = read_shard_summary(shard)
            picks = [Scene.load(shard / name).extras for name in summary["scenes"]]
            counts = dict.fromkeys(MANEUVERS, 0)
            for _, window in groupby(picks, key=lambda e: float(e["sumo_window_start_s"])):
                cats = [str(e["sumo_ego_maneuver"]) for e in window]
                for j, cat in enumerate(cats):
                    key = {m: (counts[m], MANEUVERS.index(m)) for m in MANEUVERS}
                    assert all(key[cat] < key[m] for m in cats[j + 1:] if m != cat), (shard.name, cats, counts)
                    counts[cat] += 1
            assert counts == summary["stats"]["maneuvers"]
            total = {m: total[m] + counts[m] for m in MANEUVERS}
    assert all(total[m] > 0 for m in MANEUVERS), total

    builder, cfg = val_shard_run.builder, val_shard_run.window
    counts, uses = dict.fromkeys(MANEUVERS, 0), {}
    scenes: dict[int, list[Scene]] = {}
    for s in val_shard_run.scenes:
        scenes.setdefault(int(round(float(s.extras["sumo_window_start_s"]) / DT)), []).append(s)
    starts = builder.window_starts()
    assert len(starts) >= 5 and set(starts) >= scenes.keys()
    for start in starts:
        win = builder._window(start)
        full = np.flatnonzero(win.valid.all(axis=1) & (builder.agent_type[win.agents] == AgentType.VEHICLE))
        names = builder.log.agent_names[win.agents].tolist()
        available = {names[i]: builder.maneuver(win, i) for i in full if uses.get(names[i], 0) < cfg.max_ego_repeats}
        picked = scenes.get(start, [])
        assert len(picked) == min(cfg.egos_per_window, len(available)), start
        for s in picked:
            ego, cat = str(s.extras["sumo_agent_name"][0]), str(s.extras["sumo_ego_maneuver"])
            assert available[ego] == cat
            assert cat == min(set(available.values()), key=lambda m: (counts[m], MANEUVERS.index(m))), (cat, counts)
            del available[ego]
            counts[cat] += 1
            uses[ego] = uses.get(ego, 0) + 1
    assert counts == builder.counts


def test_scene_contents_follow_waymo_conventions(sumo_tiny_val: Path) -> None:
    window = _data_config(sumo_tiny_val).window
    others = 0
    for scene in iter_scenes(sumo_tiny_val):
        assert scene.num_steps == 91 and scene.current_index == CURRENT_INDEX
        assert np.allclose(np.diff(scene.timestamps), DT)
        assert scene.ego_index == 0 and scene.agent_valid[scene.ego_index].all()
        assert scene.agent_type[scene.ego_index] == AgentType.VEHICLE
        assert scene.ego_index in scene.predict_index
        types = set(scene.map_type.tolist())
        assert MapType.LANE_SURFACE_STREET in types and MapType.ROAD_EDGE_BOUNDARY in types
        assert MapType.CROSSWALK in types and MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW in types
        assert scene.signal_lane_id.size > 0 and len(set(scene.signal_state.ravel().tolist())) > 1
        # Agents: the ego, then those whose track comes within agent_radius of its current position, nearest first.
        dist = _track_distance(scene)
        assert dist[0] == 0.0 and np.all(dist[1:] <= window.agent_radius + 1e-3), (scene.scenario_id, dist.max())
        assert np.all(np.diff(dist[1:]) >= -1e-3) and scene.num_agents <= window.max_agents
        others += scene.num_agents - 1
    assert others > 50


def test_ego_lies_on_its_ground_truth_lane(val_shard_run: ShardRun) -> None:
    """Every vehicle's box centre + L/2 along its heading is SUMO's raw front bumper, heading is SUMO's navigational
    angle turned into radians from +x; the ego's centre lies on the lane SUMO reports."""
    fcd = val_shard_run.fcd
    row = {(n, f): k for k, (n, f) in enumerate(zip(fcd["id"].tolist(), fcd["frame"].tolist(), strict=True))}
    bumper_gaps, heading_gaps, lane_dists = [], [], []
    for scene in val_shard_run.scenes:
        start = int(round(float(scene.extras["sumo_window_start_s"]) / DT))
        names = scene.extras["sumo_agent_name"].tolist()
        for i in np.flatnonzero(np.isin(scene.agent_type, [AgentType.VEHICLE, AgentType.CYCLIST])):
            t = np.flatnonzero(scene.agent_valid[i])
            k = np.array([row[(names[i], start + f)] for f in t])
            s = scene.agent_state[i, t].astype(np.float64)
            front = s[:, X:Y + 1] + s[:, LENGTH, None] / 2 * np.stack([np.cos(s[:, HEADING]), np.sin(s[:, HEADING])], 1)
            bumper_gaps.append(np.linalg.norm(front - np.stack([fcd["x"][k], fcd["y"][k]], 1), axis=1))
            heading_gaps.append(np.abs(_wrap(s[:, HEADING] - np.radians(90.0 - fcd["angle"][k]))))
        lane_of = {int(m): k for k, m in enumerate(scene.map_id)}
        lane = scene.extras["sumo_lane_id"][0]
        for t in range(0, 91, 5):
            if lane[t] >= 0 and scene.extras["sumo_lc_maneuver"][0, t] == 0:
                pts = scene.polyline(lane_of[int(lane[t])])[:, :2]
                lane_dists.append(np.linalg.norm(pts - scene.agent_state[0, t, X:Y + 1], axis=1).min())
    bumper, heading = np.concatenate(bumper_gaps), np.concatenate(heading_gaps)
    assert bumper.size > 2000 and bumper.max() < 0.01 and heading.max() < 1e-4, (bumper.max(), heading.max())
    lane_dists = np.array(lane_dists)
    assert lane_dists.size > 50
    assert np.median(lane_dists) < 0.6 and np.quantile(lane_dists, 0.95) < 1.6


def test_velocity_matches_displacement(sumo_tiny_root: Path) -> None:
    """Vehicles' (vx, vy) is the step's displacement / DT. A box turning at rate w moves its centre up to L/2 * w
    off the bumper's velocity (SUMO's speed; tight U-turns: ~3 m/s); sublane lane changes add lateral speed."""
    errors, slack = [], []
    for split in SPLITS:
        for scene in _scenes(sumo_tiny_root, split):
            veh = scene.agent_type == AgentType.VEHICLE
            s, valid = scene.agent_state[veh].astype(np.float64), scene.agent_valid[veh]
            both = valid[:, 1:] & valid[:, :-1]
            err = np.linalg.norm(np.diff(s[:, :, X:Y + 1], axis=1) / DT - s[:, 1:, VX:VY + 1], axis=-1)
            turn = np.abs(_wrap(np.diff(s[:, :, HEADING], axis=1))) / DT
            errors.append(err[both])
            slack.append((s[:, 1:, LENGTH] / 2 * turn)[both])
    err, slack = np.concatenate(errors), np.concatenate(slack)
    assert err.size > 10000
    assert np.median(err) < 0.01 and np.quantile(err - slack, 0.99) < 0.01, np.quantile(err - slack, [0.5, 0.99])
    assert np.all(err <= slack + 1.5), (err - slack).max()


def test_map_and_agents_follow_the_selection_rules(val_shard_run: ShardRun) -> None:
    """Map: exactly the network's features with a point within map_radius of the ego's route (every 10th frame),
    copied whole. Agents (from SUMO's raw FCD): the ego, then every other agent whose track comes within
    agent_radius of the ego's current box centre, nearest first, cut at max_agents."""
    m, w, fcd = val_shard_run.builder.map, val_shard_run.window, val_shard_run.fcd
    feature = np.repeat(np.arange(m.ids.size), np.diff(m.offsets))  # [P]
    truncated = 0
    for scene in val_shard_run.scenes:
        near = np.full(m.ids.size, np.inf)
        np.minimum.at(near, feature, _route_distance(m.points, scene))
        kept = np.isin(m.ids, scene.map_id)
        assert np.all(near[kept] <= w.map_radius + 1e-3) and np.all(near[~kept] > w.map_radius - 1e-3)
        assert kept.sum() == scene.map_id.size and np.all(np.diff(scene.map_id) > 0)
        for k, fid in enumerate(scene.map_id.tolist()):
            assert np.array_equal(scene.polyline(k), m.points[m.offsets[fid]:m.offsets[fid + 1]])
        start = int(round(float(scene.extras["sumo_window_start_s"]) / DT))
        rows = (fcd["frame"] >= start) & (fcd["frame"] < start + NUM_STEPS)
        names, centre, ego = fcd["id"][rows], fcd["centre"][rows], str(scene.extras["sumo_agent_name"][0])
        ego_xy = centre[(names == ego) & (fcd["frame"][rows] == start + CURRENT_INDEX)]
        assert ego_xy.shape == (1, 2)
        assert np.allclose(ego_xy[0], scene.agent_state[0, CURRENT_INDEX, X:Y + 1], atol=1e-2)
        agents, inverse = np.unique(names, return_inverse=True)
        closest = np.full(agents.size, np.inf)
        np.minimum.at(closest, inverse, np.linalg.norm(centre - ego_xy, axis=1))
        dist = dict(zip(agents.tolist(), closest.tolist(), strict=True))
        others = scene.extras["sumo_agent_name"][1:].tolist()
        kept_dist = np.array([dist.pop(n) for n in others])
        dist.pop(ego)
        assert np.all(kept_dist <= w.agent_radius + 1e-3) and np.all(np.diff(kept_dist) >= -1e-3), scene.scenario_id
        left_out = np.array([d for d in dist.values() if d <= w.agent_radius - 1e-3])  # nearer than the radius
        assert len(others) <= w.max_agents - 1
        assert left_out.size == 0 or (len(others) == w.max_agents - 1 and left_out.min() >= kept_dist.max() - 1e-3)
        truncated += left_out.size > 0
    assert truncated >= 3, truncated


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
    """Every lane switch lies inside a maneuver of the same direction, and there the lane id changes from the
    previous frame's to one of its side neighbours (left for +1, right for -1)."""
    events, checked = 0, 0
    for split in SPLITS:
        for scene in _scenes(sumo_tiny_root, split):
            ev, mv, lane = (scene.extras[k] for k in ("sumo_lc_event", "sumo_lc_maneuver", "sumo_lane_id"))
            feature = {int(m): k for k, m in enumerate(scene.map_id)}
            for i, t in zip(*np.nonzero(ev), strict=True):
                events += 1
                assert mv[i, t] == ev[i, t]
                if t == 0 or min(lane[i, t - 1], lane[i, t]) < 0:  # at the window start, or a lane off the map
                    continue
                checked += 1
                side = scene.map_left if ev[i, t] > 0 else scene.map_right
                assert lane[i, t] in side[feature[int(lane[i, t - 1])]], (scene.scenario_id, i, t, lane[i, t - 1:t + 1])
    assert events > 0 and checked >= 0.8 * events, (events, checked)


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
