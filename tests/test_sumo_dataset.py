"""The SUMO source end to end on `data=sumo_tiny`: layout, physics, ground truth, determinism, resume."""

from __future__ import annotations

import dataclasses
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
from arma.data.codes import SignalState, is_lane, is_road_edge
from arma.data.report import ego_future
from arma.data.sanity import track_sanity
from arma.data.scene import CURRENT_INDEX, DT, HEADING, LENGTH, NUM_STEPS, VX, VY, IdLists, Scene, X, Y
from arma.data.split import SUCCESS, done_shards, read_shard_summary
from arma.data.sumo import prepare as sumo_prepare
from arma.data.sumo.convert import FUTURE_SHARE, MANEUVERS, STATIONARY_PATH_M, SceneBuilder, WindowConfig
from arma.data.sumo.demand import PEDESTRIAN_TYPE, VehicleType
from arma.data.sumo.map_build import (
    CONN_DIR_CODES,
    MAP_VERSION,
    NetMap,
    build_net_map,
    internal_chain,
    offset_polyline,
    resample,
    turn_angle,
)
from arma.data.sumo.network import generate_net, parse_net
from arma.data.sumo.prepare import NetworkSpec, ShardJob
from arma.data.sumo.simulate import SimLog, resimulate, run_simulation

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
    split_dir: Path  # where its shard was written


def _read_raw_fcd(path: Path) -> dict[str, np.ndarray]:
    table = pq.read_table(path)
    cols = {n.split("_", 1)[1] if n.startswith(("vehicle_", "person_")) else n: table[n].to_numpy(zero_copy_only=False)
            for n in table.column_names}
    ok = np.array([i is not None for i in cols["id"]])
    return {"id": cols["id"][ok].astype(np.str_), "type": cols["type"][ok].astype(np.str_),
            "frame": np.rint(cols["timestep_time"][ok].astype(float) / DT).astype(np.int64),
            **{k: cols[k][ok].astype(np.float64) for k in ("x", "y", "angle")}}


def _rerun_shard(split_dir: Path, out: Path, edit: Callable[[DictConfig, NetworkSpec], NetworkSpec]) -> ShardRun:
    """A split's first shard re-run through `run_shard` with its `data` config and network edited in place by
    ``edit``, keeping SUMO's FCD and the builder."""
    stats = read_shard_summary(done_shards(split_dir)[0])["stats"]
    data = OmegaConf.create(stats["data_config"])
    network = edit(data, NetworkSpec(**stats["network_spec"]))
    kept: dict[str, Any] = {}

    def spy(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            kept[name] = fn(*args, **kwargs)
            if name == "log":  # args: net, routes, work_dir, ...; the work dir is deleted after the shard
                shutil.copyfile(Path(args[2]) / "fcd.parquet", out / "fcd.parquet")
            return kept[name]
        return wrapper

    job = ShardJob(split_dir.name, 0, str(out / split_dir.name), network, stats["sim_seed"], OmegaConf.to_yaml(data),
                   overwrite=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sumo_prepare, "run_simulation", spy("log", sumo_prepare.run_simulation))
        mp.setattr(sumo_prepare, "SceneBuilder", spy("builder", sumo_prepare.SceneBuilder))
        sumo_prepare.run_shard(job)
    fcd = _read_raw_fcd(out / "fcd.parquet")
    length = {vt.id: vt.length for vt in data.demand.vehicle_types} | {PEDESTRIAN_TYPE: data.demand.pedestrian.length}
    half = np.array([length[v] for v in fcd["type"].tolist()]) / 2
    heading = np.radians(fcd["angle"])  # navigational: 0 = north, clockwise
    fcd["centre"] = np.stack([fcd["x"] - half * np.sin(heading), fcd["y"] - half * np.cos(heading)], axis=1)
    return ShardRun(kept["builder"], fcd, data.window, list(iter_scenes(out / split_dir.name, validate=True)),
                    out / split_dir.name)


@pytest.fixture(scope="module")
def val_shard_run(sumo_tiny_val: Path, tmp_path_factory: pytest.TempPathFactory) -> ShardRun:
    """The val shard re-run through `run_shard` with `max_agents` lowered, keeping SUMO's FCD and the builder."""
    def edit(data: DictConfig, network: NetworkSpec) -> NetworkSpec:
        data.window.max_agents = SMALL_MAX_AGENTS
        return network

    return _rerun_shard(sumo_tiny_val, tmp_path_factory.mktemp("shard-run"), edit)


@pytest.fixture(scope="module")
def busy_shard_run(sumo_tiny_val: Path, tmp_path_factory: pytest.TempPathFactory) -> ShardRun:
    """The val shard re-run on its grid with 3 lanes per direction, simulated 120 s with a window every 3 s: unlike
    the tiny splits (mostly one lane, 10 scenes each) it holds every ego category, lane changes included."""
    def edit(data: DictConfig, network: NetworkSpec) -> NetworkSpec:
        data.sim.duration, data.window.stride = 120.0, 3.0
        return dataclasses.replace(network, lanes=3, random_lanes=False)

    return _rerun_shard(sumo_tiny_val, tmp_path_factory.mktemp("busy-run"), edit)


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


def test_every_maneuver_is_represented_and_balanced(sumo_tiny_root: Path, val_shard_run: ShardRun,
                                                    busy_shard_run: ShardRun) -> None:
    """Each pick takes, of the categories still available in its window, the one with the fewest scenes so far in
    its shard (ties: rarest first). Replayed exactly on the in-process shard (every window's candidates known), and
    on every shard from its scenes alone (a category picked later in a window was available before). Every category
    occurs in the busy 3-lane shard."""
    for split_dir in [*(sumo_tiny_root / "sumo_tiny" / split for split in SPLITS), busy_shard_run.split_dir]:
        for shard in done_shards(split_dir):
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
    assert all(busy_shard_run.builder.counts[m] > 0 for m in MANEUVERS), busy_shard_run.builder.counts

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


# A hand-built junction for the ego-category rule: SUMO lane id -> (centreline, connection direction code or 0).
# in_0 / in_1 run east (in_1 on the left) to x = -10; there a left turn leads north onto out_0 and a U-turn west
# onto back_0.
_TOY_CAR = VehicleType("car", "passenger", 4.8, 1.85, 1.45, 1.0)


def _toy_arc(center: tuple[float, float], radius: float, a0: float, a1: float) -> np.ndarray:
    a = np.radians(np.linspace(a0, a1, 40))
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=1)


_TOY_LANES = {
    "in_0": (np.array([[-300.0, 0.0], [-10.0, 0.0]]), 0),
    "in_1": (np.array([[-300.0, 3.2], [-10.0, 3.2]]), 0),
    ":J_0_0": (_toy_arc((-10.0, 10.0), 10.0, -90.0, 0.0), CONN_DIR_CODES["l"]),
    "out_0": (np.array([[0.0, 10.0], [0.0, 300.0]]), 0),
    ":J_1_0": (_toy_arc((-10.0, 4.8), 4.8, -90.0, 90.0), CONN_DIR_CODES["t"]),
    "back_0": (np.array([[-10.0, 9.6], [-300.0, 9.6]]), 0),
}
_TOY_LINKS = [("in_0", ":J_0_0"), (":J_0_0", "out_0"), ("in_0", ":J_1_0"), (":J_1_0", "back_0")]
_TOY_NAMES = list(_TOY_LANES)


def _toy_map() -> NetMap:
    mid = {n: i for i, n in enumerate(_TOY_NAMES)}
    shapes = [resample(shape, 1.0) for shape, _ in _TOY_LANES.values()]
    pts = np.concatenate(shapes)
    k = len(shapes)
    return NetMap(
        points=np.concatenate([pts, np.zeros((pts.shape[0], 1))], axis=1).astype(np.float32),
        offsets=np.concatenate([[0], np.cumsum([p.shape[0] for p in shapes])]).astype(np.int64),
        ids=np.arange(k, dtype=np.int64), types=np.full(k, MapType.LANE_SURFACE_STREET, np.int16),
        speed_limit=np.full(k, 13.9, np.float32),
        entry=IdLists.from_lists([[mid[a] for a, b in _TOY_LINKS if b == n] for n in _TOY_NAMES]),
        exit=IdLists.from_lists([[mid[b] for a, b in _TOY_LINKS if a == n] for n in _TOY_NAMES]),
        left=IdLists.from_lists([[mid["in_1"]] if n == "in_0" else [] for n in _TOY_NAMES]),
        right=IdLists.from_lists([[mid["in_0"]] if n == "in_1" else [] for n in _TOY_NAMES]),
        stop_lanes=IdLists.empty(k), lane_map_id=mid,
        lane_conn_dir={n: d for n, (_, d) in _TOY_LANES.items() if d},
        signal_lane=np.zeros(0, np.int64), signal_stop_point=np.zeros((0, 3), np.float32), signal_tls=[],
        signal_link=np.zeros(0, np.int64), signal_leftish=np.zeros(0, bool), lane_signals={})


def _toy_builder(route: list[str], front: np.ndarray, lateral: np.ndarray | None = None,
                 lanes: list[str] | None = None, lc_maneuvers: list[tuple[int, int, int, int]] = ()) -> SceneBuilder:
    """A SceneBuilder over a one-car SimLog: the car's front bumper is ``front[f]`` m along ``route`` at frame f
    (plus ``lateral[f]`` m to the left), its heading points from the rear (a car length back along the route) to the
    front, as SUMO's does; its lane is the route's lane under the front unless ``lanes`` names them (a switch
    between in_0 and in_1 is a lane-change event)."""
    line = np.concatenate([_TOY_LANES[n][0] if i == 0 else _TOY_LANES[n][0][1:] for i, n in enumerate(route)])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])

    def at(d: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(d, s, line[:, 0]), np.interp(d, s, line[:, 1])], axis=1)

    head, rear = at(front), at(front - _TOY_CAR.length)
    yaw = np.arctan2(head[:, 1] - rear[:, 1], head[:, 0] - rear[:, 0])
    if lateral is not None:
        head = head + lateral[:, None] * np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
    if lanes is None:
        ends = np.cumsum([np.linalg.norm(np.diff(_TOY_LANES[n][0], axis=0), axis=1).sum() for n in route])
        lanes = [route[min(int(np.searchsorted(ends, d)), len(route) - 1)] for d in front.tolist()]
    n = front.shape[0]
    events = [(0, t, 1 if lanes[t] == "in_1" else -1) for t in range(1, n)
              if lanes[t] != lanes[t - 1] and {lanes[t], lanes[t - 1]} == {"in_0", "in_1"}]
    log = SimLog(step_length=DT, num_frames=n, frame=np.arange(n), agent=np.zeros(n, np.int64), x=head[:, 0],
                 y=head[:, 1], angle=90.0 - np.degrees(yaw), speed=np.gradient(front) / DT,
                 lane=np.array([_TOY_NAMES.index(name) for name in lanes], np.int64), agent_names=np.array(["car0"]),
                 agent_vtype=np.array(["car"]), lane_names=np.array(_TOY_NAMES), frame_start=np.arange(n + 1),
                 lc_events=np.array(events, np.int64).reshape(-1, 3),
                 lc_maneuvers=np.array(lc_maneuvers, np.int64).reshape(-1, 4), tls_states={})
    cfg = WindowConfig(warmup=0.0, stride=1.0, egos_per_window=1, max_ego_repeats=10**6, agent_radius=60.0,
                       max_agents=8, map_radius=80.0, num_predict=8)
    return SceneBuilder(log, _toy_map(), [_TOY_CAR], cfg, np.random.default_rng(0), "toy", "toy")


def _toy_category(builder: SceneBuilder, start: int) -> str:
    """The category the ego picking gives the toy car in the window starting at frame ``start``."""
    ((_, category),) = builder._choose_egos(builder._window(start))
    return category


def _turning_frames(builder: SceneBuilder) -> tuple[int, int]:
    """First and last frame whose heading differs from the previous frame's."""
    turning = np.flatnonzero(np.abs(np.diff(builder.rows_state[:, 2])) > 1e-6) + 1
    return int(turning[0]), int(turning[-1])


def test_turn_mostly_outside_the_future_is_not_a_turn() -> None:
    """A left turn counts when more than half of its heading change over the whole passage (front entering the
    connector to rear leaving it) lies in frames 11..90, not when the connector merely shows up there."""
    builder = _toy_builder(["in_0", ":J_0_0", "out_0"], 5.0 + np.arange(500.0))  # 10 m/s
    a, b = _turning_frames(builder)
    assert 15 < b - a < 30  # a 15.7 m quarter circle plus a car length at 1 m per frame
    quarter, three_quarters = a + (b - a) // 4, b - (b - a) // 4
    assert _toy_category(builder, three_quarters - (CURRENT_INDEX + 1)) == "keep_lane"  # mostly before frame 11
    assert _toy_category(builder, quarter - (CURRENT_INDEX + 1)) == "turn_left"
    assert _toy_category(builder, quarter - (NUM_STEPS - 1)) == "keep_lane"  # mostly after frame 90
    assert _toy_category(builder, three_quarters - (NUM_STEPS - 1)) == "turn_left"


def test_waiting_u_turn_car_is_stationary() -> None:
    """A car standing 2 m into the turnaround for the whole window is `stationary`; once it drives the U-turn
    inside a window's future, `u_turn`."""
    f = np.arange(600.0)
    front = np.where(f < 400, np.minimum(5.0 + f, 292.0), 292.0 + (f - 400))  # waits at 292 m from frame 287 to 400
    builder = _toy_builder(["in_0", ":J_1_0", "back_0"], front)
    assert builder.passages.turning.size == 1 and abs(builder.passages.turning[0] - np.pi) < 0.05
    assert _toy_category(builder, 300) == "stationary"
    assert _toy_category(builder, 390) == "u_turn"


def test_u_turn_cut_by_the_simulation_end_is_judged_by_the_lane_shape() -> None:
    """A track that ends in the turnaround (the simulation stops) has not shown its whole turn: its passage counts
    the connection's shape (180 degrees), so the part seen is not most of a U-turn."""
    builder = _toy_builder(["in_0", ":J_1_0", "back_0"], 5.0 + np.arange(295.0))  # 9 m into the 15 m turnaround
    seen = builder.track_heading[-1] - builder.track_heading_before[builder.passages.first_row[0]]
    assert 0.3 * np.pi < seen < FUTURE_SHARE * np.pi  # what the track shows alone would be the whole passage
    assert abs(builder.passages.turning[0] - np.pi) < 0.05
    assert _toy_category(builder, 295 - NUM_STEPS) == "keep_lane"


def _smooth(f: np.ndarray, f0: float, f1: float) -> np.ndarray:
    tau = np.clip((f - f0) / (f1 - f0), 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * tau))


def test_lane_change_mostly_outside_the_future_is_not_a_lane_change() -> None:
    """A lane change counts when more than half of its lateral motion over SUMO's maneuver (start to end) lies in
    frames 11..90."""
    f = np.arange(200.0)
    front = 5.0 + f
    # Starting 1.2 m left of in_0's centre, the car crosses into in_1 (at 1.6 m) early in its 2 m move, frames
    # 100..140: the switch lies in the window ending at frame 115, but most of the motion comes after it.
    lateral = 1.2 + 2.0 * _smooth(f, 100, 140)
    lanes = ["in_1" if d > 1.6 else "in_0" for d in lateral.tolist()]
    assert 100 < lanes.index("in_1") < 115
    builder = _toy_builder(["in_0"], front, lateral, lanes, [(0, 100, 140, 1)])
    assert _toy_category(builder, 115 - (NUM_STEPS - 1)) == "keep_lane"
    assert _toy_category(builder, 135 - (NUM_STEPS - 1)) == "lane_change_left"
    assert _toy_category(builder, 105 - (CURRENT_INDEX + 1)) == "lane_change_left"
    # SUMO's maneuver lasts 60..140 but the car moves over frames 60..90 only: a future from frame 84 holds most of
    # the maneuver's frames and little of its motion.
    lateral = 3.2 * _smooth(f, 60, 90)
    lanes = ["in_1" if d > 1.6 else "in_0" for d in lateral.tolist()]
    builder = _toy_builder(["in_0"], front, lateral, lanes, [(0, 60, 140, 1)])
    assert _toy_category(builder, 84 - (CURRENT_INDEX + 1)) == "keep_lane"
    assert _toy_category(builder, 70 - (CURRENT_INDEX + 1)) == "lane_change_left"


def _red_ahead(scene: Scene, t: int) -> bool:
    """The ego's lane at frame t has signals on its connections and all show stop."""
    lane = int(scene.extras["sumo_lane_id"][0, t])
    if lane < 0:
        return False
    exits = scene.map_exit[int(np.flatnonzero(scene.map_id == lane)[0])]
    sig = np.flatnonzero(np.isin(scene.signal_lane_id, exits))
    return sig.size > 0 and bool(np.isin(scene.signal_state[t, sig], [SignalState.STOP, SignalState.ARROW_STOP]).all())


def test_ego_futures_match_their_tags(sumo_tiny_root: Path, busy_shard_run: ShardRun) -> None:
    """Measured from the written scenes' arrays over frames 10..90 (grids: every turn is 90 degrees), every ego's
    future shows its tag: U-turns turn more than half of 180 degrees, turns more than half of 90 (5 degrees spared
    for the heading outside the junction), lane changes move sideways towards their side, stationary egos travel
    less than STATIONARY_PATH_M, the rest travel more; stop_at_red egos stand at a red light; no other ego turns
    most of a turn."""
    scenes = [s for split in SPLITS for s in _scenes(sumo_tiny_root, split)] + busy_shard_run.scenes
    seen: dict[str, list[float]] = {}
    for scene in scenes:
        f = ego_future(scene)
        cat, path, turn, lateral = f["maneuver"], f["path_m"], f["heading_deg"], f["lateral_m"]
        seen.setdefault(cat, []).append(lateral)
        assert (path < STATIONARY_PATH_M) == (cat == "stationary") or cat == "stop_at_red", (scene.scenario_id, f)
        if cat == "u_turn":
            assert turn > 90.0, (scene.scenario_id, f)
        elif cat in ("turn_left", "turn_right"):
            assert (turn if cat == "turn_left" else -turn) > 40.0, (scene.scenario_id, f)
        else:
            assert abs(turn) < 50.0, (scene.scenario_id, f)
        if cat.startswith("lane_change"):
            assert (lateral if cat == "lane_change_left" else -lateral) > 0.25, (scene.scenario_id, f)
        if cat == "stop_at_red":
            speed = np.linalg.norm(scene.agent_state[0, :, VX:VY + 1], axis=-1)
            assert any(speed[t] < 0.3 and _red_ahead(scene, t) for t in range(CURRENT_INDEX + 1, NUM_STEPS)), f
    assert set(seen) == set(MANEUVERS), seen.keys()
    changes = np.abs(seen["lane_change_left"] + seen["lane_change_right"])
    assert changes.size >= 5 and np.median(changes) > 1.75, changes  # typically most of a 3.2 m lane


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
    off the bumper's velocity (SUMO's speed; tight U-turns: ~3 m/s); sublane lane changes add lateral speed. On
    junction lanes SUMO's own front position now and then steps short (a left turn through an internal junction:
    0.3 m instead of 0.6 m at 6 m/s), rare and bounded."""
    errors, slack, junction = [], [], []
    for split in SPLITS:
        for scene in _scenes(sumo_tiny_root, split):
            veh = scene.agent_type == AgentType.VEHICLE
            s, valid = scene.agent_state[veh].astype(np.float64), scene.agent_valid[veh]
            both = valid[:, 1:] & valid[:, :-1]
            err = np.linalg.norm(np.diff(s[:, :, X:Y + 1], axis=1) / DT - s[:, 1:, VX:VY + 1], axis=-1)
            turn = np.abs(_wrap(np.diff(s[:, :, HEADING], axis=1))) / DT
            conn = scene.extras["sumo_conn_dir"][veh]
            errors.append(err[both])
            slack.append((s[:, 1:, LENGTH] / 2 * turn)[both])
            junction.append(((conn[:, 1:] != 0) | (conn[:, :-1] != 0))[both])
    err, slack, junction = np.concatenate(errors), np.concatenate(slack), np.concatenate(junction)
    assert err.size > 10000 and junction.sum() > 1000
    assert np.median(err) < 0.01 and np.quantile(err - slack, 0.99) < 0.01, np.quantile(err - slack, [0.5, 0.99])
    assert np.all(err[~junction] <= slack[~junction] + 1.5), (err - slack)[~junction].max()
    assert np.mean(err[junction] > slack[junction] + 1.5) < 1e-3 and np.all(err <= slack + 3.0), (err - slack).max()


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


def _check_curbs(net_path: Path) -> tuple[int, int, int]:
    """Each approach's curb runs from its road edge to the exit road edge of its sharpest right turn, one curb per
    approach; -> (approaches, turns split at an internal junction, approaches with several right turns)."""
    net = parse_net(net_path)
    m = build_net_map(net, 1.0)
    edges = [m.points[m.offsets[k]:m.offsets[k + 1], :2] for k in np.flatnonzero(is_road_edge(m.types))]
    starts, ends = np.array([e[0] for e in edges]), np.array([e[-1] for e in edges])
    rightmost = {min((ln for ln in e.lanes if ln.drivable), key=lambda ln: ln.index).id
                 for e in net.normal_edges() if any(ln.drivable for ln in e.lanes)}
    turns: dict[str, list] = {}
    for c in net.connections:
        if c.from_lane in rightmost and c.via and c.direction in ("r", "R") and c.via in net.lanes:
            turns.setdefault(c.from_lane, []).append((turn_angle(internal_chain(net, c.via)), c))
    split = 0
    for lane, options in turns.items():
        _, c = min(options, key=lambda o: o[0])
        split += len(internal_chain(net, c.via)) > 1
        come, go = net.lanes[lane], net.lanes[c.to_lane]
        approach_end = offset_polyline(come.shape, -come.width / 2)[-1]
        exit_start = offset_polyline(go.shape, -go.width / 2)[0]
        curb = np.flatnonzero(np.linalg.norm(starts - approach_end, axis=1) < 1.0)  # offsets differ at a skew
        assert curb.size == 1 and np.linalg.norm(ends[curb[0]] - exit_start) < 1.0, (net_path.name, c.via, curb)
    return len(turns), split, sum(len(o) > 1 for o in turns.values())


def test_junction_curbs_close_every_corner(sumo_tiny_val: Path, tmp_path: Path) -> None:
    """Map version 3: each approach's curb runs along its sharpest right turn from the approach's road edge to the
    exit's, also where SUMO splits the turn at an internal junction (version 1 stopped it there, metres short), and
    a slighter right turn at a skewed junction draws none (version 2 drew it across the junction)."""
    grids = [_check_curbs(p) for p in sorted((sumo_tiny_val / "networks").glob("*.net.xml"))]
    assert sum(g[0] for g in grids) > 10 and sum(g[1] for g in grids) > 0, grids
    skewed = generate_net(tmp_path / "rand.net.xml", "rand", 2, False, 5, 3, 150.0, 15, 90.0, 220.0,
                          "traffic_light", 40.0, True, tmp_path)
    assert _check_curbs(skewed)[2] > 0  # an approach with two right turns


def test_a_shard_of_an_older_map_version_is_regenerated(sumo_tiny_val: Path, tmp_path: Path) -> None:
    source = done_shards(sumo_tiny_val)[0]
    stats = read_shard_summary(source)["stats"]
    out = tmp_path / "val"
    shutil.copytree(source, out / source.name)
    job = ShardJob("val", 0, str(out), NetworkSpec(**stats["network_spec"]), stats["sim_seed"], stats["data_config"],
                   overwrite=False)
    assert stats["map_version"] == MAP_VERSION and sumo_prepare.run_shard(job).get("reused")
    marker = out / source.name / SUCCESS
    summary = json.loads(marker.read_text())
    summary["stats"]["map_version"] = MAP_VERSION - 1
    marker.write_text(json.dumps(summary))
    again = sumo_prepare.run_shard(job)
    assert not again.get("reused") and read_shard_summary(out / source.name)["stats"]["map_version"] == MAP_VERSION
    assert [p.read_bytes() for p in scene_files(out)] == [p.read_bytes() for p in sorted(source.glob("*.npz"))]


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


def test_a_saved_state_replays_with_the_runs_seed_and_branches_with_another(sumo_tiny_val: Path,
                                                                            tmp_path: Path) -> None:
    stats = read_shard_summary(done_shards(sumo_tiny_val)[0])["stats"]
    data, seed = OmegaConf.create(stats["data_config"]), int(stats["sim_seed"])
    net, _, _, _ = sumo_prepare.network_demand(
        sumo_prepare.build_network(NetworkSpec(**stats["network_spec"]), data, tmp_path), data, seed, tmp_path)
    routes, lat, time, frames = tmp_path / "trips.rou.xml", float(data.sim.lateral_resolution), 40.0, 10
    run = run_simulation(net, routes, tmp_path, time + 2.0, DT, lat, seed, save_states=(time,))
    now = int(round(time / DT)) - 1  # the state holds the agents after this frame

    def frame(log: SimLog, f: int) -> dict[str, tuple[float, float, float]]:
        rows = slice(log.frame_start[f], log.frame_start[f + 1])
        return {str(n): (x, y, v) for n, x, y, v in
                zip(log.agent_names[log.agent[rows]], log.x[rows], log.y[rows], log.speed[rows], strict=True)}

    replay, branch = (resimulate(net, routes, tmp_path, time, frames, DT, lat, s) for s in (seed, seed + 1))
    assert replay.frame.min() == now + 1 and replay.frame.max() == now + frames
    people = [n for n in frame(run, now + 1) if n.startswith("p")]
    assert people and set(frame(replay, now + 1)) == set(frame(run, now + 1))  # persons are in the state too
    same, differ = [], []  # per moving agent and frame: the replay's speed equals the run's; the branch's differs
    for f in range(now + 1, now + frames + 1):
        ours, theirs, other = frame(run, f), frame(replay, f), frame(branch, f)
        moving = [n for n in ours if ours[n][2] > 1.0 and n in theirs and n in other]
        same.append([abs(ours[n][2] - theirs[n][2]) < 1e-6 for n in moving])
        differ.append([abs(ours[n][2] - other[n][2]) > 1e-6 for n in moving])
    assert len(same[0]) >= 5 and np.mean(same[0]) >= 0.95  # SUMO's speeds continue the run
    assert np.mean(np.concatenate(same)) >= 0.9  # (a reload is not bit-exact: a few agents drift apart later)
    assert np.mean(np.concatenate(differ)) > 0.3  # another seed draws other dawdling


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


def test_fewer_simulations_per_network_are_the_first_shards_of_the_full_split(tmp_path: Path) -> None:
    from helpers import ROOT

    data = OmegaConf.load(ROOT / "conf" / "data" / "sumo.yaml")

    def jobs(sims: int) -> list[ShardJob]:
        cfg = OmegaConf.create({"data": data, "seed": 0, "overwrite": False})
        cfg.data.splits.train.sims_per_network = sims
        assert sumo_prepare.planned_shards(cfg, "train") == data.splits.train.networks * sims
        return sumo_prepare.shard_jobs(cfg, "train", tmp_path)

    one, two = jobs(1), jobs(2)
    assert len(two) == 2 * len(one) == 2 * data.splits.train.networks
    assert one == two[:len(one)]  # same index, network, simulation seed and shard config
    assert [j.network for j in two[len(one):]] == [j.network for j in one]  # the second simulation of each
    assert {j.sim_seed for j in one}.isdisjoint(j.sim_seed for j in two[len(one):])
