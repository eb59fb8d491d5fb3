"""arma.metrics.realism: agreement with the official Waymo code (committed fixtures), known answers, bad input.

The fixtures under tests/fixtures/realism were scored by waymo-open-dataset 1.6.7 with
scripts/official_realism_fixtures.py (which also documents how to regenerate them); the WOMD-sized
scene is rebuilt from benchmarks/realism_metrics.py, only its official scores are stored.
"""

from __future__ import annotations

import importlib.util
import json
import math
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import torch

from arma.data.codes import MapType, SignalState
from arma.data.scene import IdLists, Scene, SceneError
from arma.metrics.realism import (
    Features,
    Quirks,
    aggregate,
    compute_features,
    evaluated_object_ids,
    score_features,
    score_scenario,
    simulated_object_ids,
)
from arma.metrics.realism.config import BERNOULLI_PSEUDOCOUNT
from arma.metrics.realism.interaction import distance_to_nearest_object, time_to_collision
from arma.metrics.realism.map_features import polyline_segments, signed_distance_to_segments, stretched_key
from arma.metrics.realism.spatial import SegmentIndex, segment_samples
from arma.metrics.realism.traffic_light import nearest_lane, polyline_lanes

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "realism"
OFFICIAL = json.loads((FIXTURES / "official.json").read_text())
GEOMETRY = dict(np.load(FIXTURES / "official_geometry.npz"))  # feature-level inputs and official outputs
OFFICIAL_DISTANCE = dict(np.load(FIXTURES / "official_features.npz"))  # "<case>/distance_to_nearest_object"
WOMD_SIZED = json.loads((FIXTURES / "official_womd_sized.json").read_text())
CASES = sorted(OFFICIAL["cases"])
PARTLY_VALID = ("partly_valid", "partly_valid_replay", "validity_vanishes", "validity_occluded",
                "validity_no_history", "validity_no_future", "validity_pedestrian_sizes", "validity_late_track")
TOLERANCE = 1e-5
STEPS, CURRENT = 91, 10


@cache
def fixture(case: str) -> tuple[Scene, dict[str, np.ndarray]]:
    with np.load(FIXTURES / f"{case}.npz") as z:
        scene = Scene.from_arrays({k[6:]: z[k] for k in z.files if k.startswith("scene/")})
        rolls = {k[9:]: z[k] for k in z.files if k.startswith("rollouts/")}
    return scene, rolls


@cache
def features(case: str) -> Features:
    scene, r = fixture(case)
    return compute_features(scene, r["object_id"], r["x"], r["y"], r["z"], r["heading"], distance_cap=40.0)


def ours(case: str, year: str) -> dict[str, float]:
    return score_features(features(case), config=year)


def assert_close(got: dict[str, float], want: dict[str, float], where: str) -> None:
    bad = {k: (got[k], v) for k, v in want.items()
           if not (abs(got[k] - v) <= TOLERANCE or (math.isnan(v) and math.isnan(got[k])))}
    assert not bad, f"{where}: (arma, official) differ: {bad}"


# ----------------------------------------------------------------------------------------------------------------
# Agreement with the official code
# ----------------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("year", ["2024", "2025"])
@pytest.mark.parametrize("case", CASES)
def test_matches_official(case: str, year: str) -> None:
    want = OFFICIAL["cases"][case][year]
    got = ours(case, year)
    assert set(want) <= set(got)
    assert_close(got, want, f"{case} / {year}")


@pytest.mark.parametrize("year", ["2024", "2025"])
def test_aggregate_matches_official(year: str) -> None:
    got = aggregate([ours(case, year) for case in CASES], config=year)
    assert_close(got, OFFICIAL["aggregate"][year], f"aggregate / {year}")


@pytest.mark.parametrize("case", CASES)
def test_distance_to_nearest_object_matches_official_per_step(case: str) -> None:
    """Log and every rollout, every evaluated object and step (partly valid logs: which objects count when)."""
    want = OFFICIAL_DISTANCE[f"{case}/distance_to_nearest_object"]  # [1 + R, E, 80]
    got = features(case).distance_to_nearest_object.numpy()
    cap = 40.0  # features() reports distances past the histogram's top as 1e10, as the official's empty steps
    np.testing.assert_allclose(np.minimum(got, cap), np.minimum(want, cap), atol=5e-4, rtol=0, err_msg=case)


def test_partly_valid_fixtures_hold_each_kind() -> None:
    """The partial-validity fixtures hold what they are named for (else agreeing on them proves little)."""
    assert set(PARTLY_VALID) <= set(CASES)
    for case in PARTLY_VALID[2:]:  # one object of the named kind each
        assert not fixture(case)[0].agent_valid.all() or case == "validity_pedestrian_sizes", case
    scene, _ = fixture("partly_valid")
    valid, cur = scene.agent_valid, scene.current_index
    sim = valid[:, cur]
    assert (~valid[sim, cur + 1:]).any(axis=1).sum() >= 3  # vanishing, occluded, no future
    assert (sim & ~valid[:, :cur].any(axis=1)).any()  # no history
    assert (~sim & valid[:, 30]).any()  # the late track
    evaluated = np.isin(scene.agent_id, evaluated_object_ids(scene))
    assert (evaluated & sim & ~valid[:, cur + 1:].any(axis=1)).any()  # evaluated, no valid future
    pedestrian = scene.agent_type == 2
    assert (np.ptp(scene.agent_state[pedestrian, cur + 1:, 6], axis=1) > 0.1).all()  # per-step sizes
    assert set(scene.agent_type.tolist()) >= {1, 2, 3, 4}
    replay_scene, replay = fixture("partly_valid_replay")
    sim_valid = replay_scene.agent_valid[replay_scene.agent_valid[:, cur], cur + 1:]  # [A, 80]
    assert (replay["x"][:, ~sim_valid] == 0).all() and (~sim_valid).any()  # zero-filled invalid steps


def _womd_sized() -> tuple[Scene, dict[str, np.ndarray]]:
    """The WOMD-sized scene and rollouts of benchmarks/realism_metrics.py (generated, not stored)."""
    spec = importlib.util.spec_from_file_location("realism_benchmark", ROOT / "benchmarks" / "realism_metrics.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    scene = bench.city_scene()
    rolls = bench.city_rollouts(scene)
    assert bench.fingerprint(scene, rolls) == pytest.approx(WOMD_SIZED["fingerprint"], rel=1e-9), (
        "the benchmark's scene changed: rescore it (benchmarks/realism_metrics.py 1 --write-official)")
    return scene, rolls


def test_womd_sized_scene_matches_official() -> None:
    """63 simulated agents (some leave, are occluded or appear late), 310 map features, 32 × 80 rollouts."""
    scene, r = _womd_sized()
    assert simulated_object_ids(scene).size >= 60 and scene.num_map_features >= 300 and r["x"].shape[0] == 32
    assert not scene.agent_valid[scene.agent_valid[:, CURRENT]].all()
    f = compute_features(scene, r["object_id"], r["x"], r["y"], r["z"], r["heading"], distance_cap=40.0)
    for year in ("2024", "2025"):
        assert_close(score_features(f, config=year), WOMD_SIZED["configs"][year], f"womd_sized / {year}")


def _f64(a: np.ndarray) -> torch.Tensor:
    """An official float32 input, widened."""
    return torch.from_numpy(np.asarray(a).astype(np.float32).astype(np.float64))


def _split(points: np.ndarray, offsets: np.ndarray) -> list[np.ndarray]:
    return [_f64(points[a:b]).numpy() for a, b in zip(offsets[:-1], offsets[1:], strict=True)]


def test_road_edge_distance_matches_official() -> None:
    """Spiky closed loop (wraps), short closed loop (does not), hairpins, an overpass; points near vertices."""
    segments = polyline_segments(_split(GEOMETRY["edges"], GEOMETRY["edge_offsets"]))
    got = signed_distance_to_segments(_f64(GEOMETRY["edge_points"]), segments).numpy()
    np.testing.assert_allclose(got, GEOMETRY["edge_distance"], atol=1e-4, rtol=0)


def test_box_distance_matches_official() -> None:
    x, y, heading, length, width = (_f64(GEOMETRY["boxes"][..., i])[None] for i in range(5))  # [1, 2, P]
    got = distance_to_nearest_object(x, y, heading, length[0], width[0], torch.ones_like(x, dtype=torch.bool),
                                     torch.tensor([0]))[0, 0].numpy()
    np.testing.assert_allclose(got, GEOMETRY["box_distance"], atol=1e-4, rtol=0)


def test_time_to_collision_matches_official() -> None:
    """Objects heading near 0 and near +-pi (the official does not wrap heading differences), gaps in validity."""
    x, y, heading, length, width = (_f64(GEOMETRY["ttc"][i])[None] for i in range(5))  # [1, 10, 40]
    got = time_to_collision(x, y, heading, length[0], width[0], torch.from_numpy(GEOMETRY["ttc_valid"])[None],
                            torch.arange(0, 10, 2), 0.1)[0].numpy()
    want = GEOMETRY["ttc_out"][:, 1:]
    assert (want < 5).sum() > 20
    np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)


def test_nearest_lane_matches_official() -> None:
    """The official's mis-signed distance and padding segments, lanes of different lengths, points near their ends."""
    lines = [line[:, :2] for line in _split(GEOMETRY["lanes"], GEOMETRY["lane_offsets"])]
    lanes = polyline_lanes(lines, np.arange(len(lines)), official=True)
    got = nearest_lane(_f64(GEOMETRY["lane_points"]), lanes, official=True).numpy()
    np.testing.assert_array_equal(got, GEOMETRY["nearest_lane"])
    assert not np.array_equal(nearest_lane(_f64(GEOMETRY["lane_points"]), polyline_lanes(lines, np.arange(len(lines)),
                                                                                          official=False),
                                           official=False).numpy(), got)


def test_fixtures_exercise_every_event() -> None:
    """The fixtures hold collisions, off-road, red-light violations and following (else agreement proves little)."""
    official = OFFICIAL["cases"]
    assert official["collision"]["2025"]["simulated_collision_rate"] > 0
    assert official["offroad_ring"]["2025"]["simulated_offroad_rate"] > 0
    assert official["red_light"]["2025"]["simulated_traffic_light_violation_rate"] > 0
    assert official["following"]["2025"]["time_to_collision_likelihood"] < 1
    assert official["log_replay"]["2025"]["min_average_displacement_error"] == 0


# ----------------------------------------------------------------------------------------------------------------
# Hand-built cases with known answers
# ----------------------------------------------------------------------------------------------------------------

def _scene(agents: list[tuple[int, np.ndarray]], features: list[tuple[int, np.ndarray]],
           signals: list[tuple[int, np.ndarray, tuple[float, float]]] = (), predict: tuple[int, ...] = (),
           scenario_id: str = "hand") -> Scene:
    """A scene from (type, state [91, 9]) agents, (map type, points [n, 2]) features and (lane, state [91], stop)."""
    k = len(features)
    pts = [np.concatenate([p, np.zeros((len(p), 1))], axis=1) for _, p in features]
    return Scene(
        scenario_id=scenario_id, timestamps=np.arange(STEPS) * 0.1, current_index=CURRENT,
        agent_id=np.arange(1, len(agents) + 1, dtype=np.int64), agent_type=np.asarray([t for t, _ in agents], np.int8),
        agent_state=np.stack([s for _, s in agents]).astype(np.float32),
        agent_valid=np.ones((len(agents), STEPS), bool),
        ego_index=0, predict_index=np.asarray(predict, np.int64), interest_index=np.zeros(0, np.int64),
        map_points=np.concatenate(pts).astype(np.float32),
        map_offsets=np.concatenate([[0], np.cumsum([len(p) for p in pts])]).astype(np.int64),
        map_id=np.arange(100, 100 + k, dtype=np.int64), map_type=np.asarray([t for t, _ in features], np.int16),
        map_speed_limit=np.zeros(k, np.float32), map_entry=IdLists.empty(k), map_exit=IdLists.empty(k),
        map_left=IdLists.empty(k), map_right=IdLists.empty(k), map_stop_lanes=IdLists.empty(k),
        signal_lane_id=np.asarray([s[0] for s in signals], np.int64),
        signal_state=np.stack([s[1] for s in signals], 1).astype(np.int8) if signals else np.zeros((STEPS, 0), np.int8),
        signal_stop_point=np.asarray([[*s[2], 0.0] for s in signals], np.float32).reshape(-1, 3),
    ).validate()


def _car(x0: float, y0: float, speed: float, heading: float = 0.0) -> np.ndarray:
    """State [91, 9] of a 4.5 × 2 m car at constant velocity, at (x0, y0) at the current step."""
    t = (np.arange(STEPS) - CURRENT) * 0.1
    s = np.zeros((STEPS, 9))
    s[:, 0], s[:, 1] = x0 + speed * np.cos(heading) * t, y0 + speed * np.sin(heading) * t
    s[:, 2], s[:, 3] = 0.75, heading
    s[:, 4], s[:, 5] = speed * np.cos(heading), speed * np.sin(heading)
    s[:, 6:9] = 4.5, 2.0, 1.5
    return s


def _road(y_low: float = -4.0, y_high: float = 8.0) -> list[tuple[int, np.ndarray]]:
    """A lane along +x at y = 0 and road edges at y_low (heading +x) and y_high (heading -x)."""
    xs = np.linspace(-100.0, 300.0, 81)
    return [(int(MapType.LANE_SURFACE_STREET), np.stack([xs, np.zeros_like(xs)], 1)),
            (int(MapType.ROAD_EDGE_BOUNDARY), np.stack([xs, np.full_like(xs, y_low)], 1)),
            (int(MapType.ROAD_EDGE_BOUNDARY), np.stack([xs[::-1], np.full_like(xs, y_high)], 1))]


def _log_rollouts(scene: Scene, num: int) -> dict[str, np.ndarray]:
    ids = simulated_object_ids(scene)
    fut = scene.agent_state[np.isin(scene.agent_id, ids), CURRENT + 1:]  # [A, 80, 9]
    return {"object_id": ids, **{k: np.repeat(fut[None, :, :, c], num, 0) for k, c in
                                 (("x", 0), ("y", 1), ("z", 2), ("heading", 3))}}


def _score(scene: Scene, r: dict[str, np.ndarray], **kw: object) -> dict[str, float]:
    return score_scenario(scene, r["object_id"], r["x"], r["y"], r["z"], r["heading"], **kw)


def _bernoulli(hits: int, total: int, log_hit: bool = False) -> float:
    pc = BERNOULLI_PSEUDOCOUNT
    return ((hits if log_hit else total - hits) + pc) / (total + 2 * pc)


def test_exactly_one_collision() -> None:
    scene = _scene([(1, _car(0, 0, 10)), (1, _car(40, 0, 10))], _road())  # only the SDC is evaluated
    r = _log_rollouts(scene, 4)
    r["x"][2, 0, 30:] = r["x"][2, 1, 30:] - 3.0  # rollout 2: the SDC jumps into the car ahead
    m = _score(scene, r)
    assert m["simulated_collision_rate"] == pytest.approx(1 / 4)
    assert m["collision_indication_likelihood"] == pytest.approx(_bernoulli(1, 4), rel=1e-12)
    assert _score(scene, _log_rollouts(scene, 4))["simulated_collision_rate"] == 0


def test_rollout_leaving_the_road() -> None:
    scene = _scene([(1, _car(0, 0, 10))], _road())
    r = _log_rollouts(scene, 5)
    r["y"][3, 0] = -0.2 * np.arange(1, 81)  # rollout 3 drifts across the edge at y = -4
    m = _score(scene, r)
    assert m["simulated_offroad_rate"] == pytest.approx(1 / 5)
    assert m["offroad_indication_likelihood"] == pytest.approx(_bernoulli(1, 5), rel=1e-12)


def _full(value: float) -> torch.Tensor:
    return torch.full((2, 3), value, dtype=torch.float64)


def test_known_distances() -> None:
    """Rounded-box distances, time to collision and road-edge distances with closed-form answers."""
    x = torch.tensor([[0.0, 10.0, 3.0]], dtype=torch.float64)[..., None]  # [S=1, A=3, T=1]
    y = torch.tensor([[0.0, 0.0, 6.0]], dtype=torch.float64)[..., None]
    heading = torch.zeros_like(x)
    length = torch.tensor([4.5, 4.5, 4.5], dtype=torch.float64)[:, None]
    width = torch.full_like(length, 2.0)
    valid = torch.ones_like(x, dtype=torch.bool)
    dist = distance_to_nearest_object(x, y, heading, length, width, valid, torch.tensor([0, 1]))
    assert dist[0, 0, 0].item() == pytest.approx(min(10 - 4.5, 6 - 2.0))  # the one beside is nearer
    r = 0.35 * 2.0  # corner radius; agent 2 is beside agent 1, corner to corner
    corner = math.hypot(10 - 3 - (4.5 - 2 * r), 6 - (2.0 - 2 * r)) - 2 * r
    assert dist[0, 1, 0].item() == pytest.approx(corner)
    steps = torch.arange(3, dtype=torch.float64)
    xs = torch.stack([10.0 * 0.1 * steps, 20.0 + 0 * steps])[None]  # [1, 2, 3]: ego at 10 m/s, a parked car
    ttc = time_to_collision(xs, torch.zeros_like(xs), torch.zeros_like(xs), _full(4.5), _full(2.0),
                            torch.ones_like(xs, dtype=torch.bool), torch.tensor([0]), 0.1)
    assert ttc[0, 0, 0].item() == pytest.approx((20 - 1.0 - 4.5) / 10)
    edge = polyline_segments([np.array([[-50.0, -2.0, 0.0], [50.0, -2.0, 0.0]])])  # road above it (on its left)
    pts = torch.tensor([[0.0, -1.0, 0.0], [0.0, -3.5, 0.0]], dtype=torch.float64)
    assert signed_distance_to_segments(pts, edge).tolist() == pytest.approx([-1.0, 1.5])


def _red_light_scene(stop_x: float) -> Scene:
    """A lane with a stop point at stop_x, red throughout; the SDC stops 10 m before it in the log."""
    features = _road()
    state = _car(0, 0, 0)
    return _scene([(1, state)], features, [(100, np.full(STEPS, int(SignalState.STOP)), (stop_x, 0.0))])


def test_red_light_crossing() -> None:
    scene = _red_light_scene(stop_x=12.5)  # in the middle of a lane segment: both variants see it
    r = _log_rollouts(scene, 4)
    r["x"][1, 0] = 0.55 * np.arange(1, 81)  # rollout 1 drives through the red light
    for quirks in (True, False):
        m = _score(scene, r, official_quirks=quirks)
        assert m["simulated_traffic_light_violation_rate"] == pytest.approx(1 / 4)
        assert m["traffic_light_violation_likelihood"] == pytest.approx(_bernoulli(1, 4), rel=1e-12)


def test_perfect_replay_has_zero_min_ade() -> None:
    scene, r = fixture("following")
    m = _score(scene, _log_rollouts(scene, 3))
    assert m["min_average_displacement_error"] == 0 and m["average_displacement_error"] == 0
    assert OFFICIAL["cases"]["log_replay"]["2025"]["min_average_displacement_error"] == 0


def test_rollout_order_does_not_matter() -> None:
    scene, r = fixture("mixed_types")
    perm = np.random.default_rng(0).permutation(r["object_id"].size)
    shuffled = {"object_id": r["object_id"][perm], **{k: r[k][:, perm] for k in ("x", "y", "z", "heading")}}
    assert _score(scene, shuffled) == ours("mixed_types", "2025")  # the public entry point, objects in any order


def test_object_id_conventions() -> None:
    scene, _ = fixture("invalid_frames")
    current = scene.agent_valid[:, scene.current_index]
    assert simulated_object_ids(scene).tolist() == scene.agent_id[current].tolist()
    assert not current.all()  # the fixture has an agent that appears later: not simulated
    want = sorted(set(scene.agent_id[scene.predict_index].tolist()) | {int(scene.agent_id[scene.ego_index])})
    assert evaluated_object_ids(scene).tolist() == want


# ----------------------------------------------------------------------------------------------------------------
# Quirks
# ----------------------------------------------------------------------------------------------------------------

def test_quirk_red_light_at_lane_start() -> None:
    """The official nearest-lane search misses a crossing at a controlled lane's start; the corrected one sees it."""
    scene, r = fixture("red_light")
    row = evaluated_object_ids(scene).tolist().index(int(scene.agent_id[2]))  # runs the red at the lane's start
    official = features("red_light")
    fixed = compute_features(scene, r["object_id"], r["x"], r["y"], r["z"], r["heading"],
                             official_quirks=Quirks(lane_search_bug=False))
    assert not official.traffic_light_violation[:, row].any()
    assert fixed.traffic_light_violation[0, row].any()
    rate = "simulated_traffic_light_violation_rate"
    assert score_features(fixed)[rate] > score_features(official)[rate]
    assert Quirks.of(True) == Quirks() and not any(vars(Quirks.of(False)).values())


def test_other_quirks_change_the_answer() -> None:
    f = features("red_light")
    base = score_features(f)
    for name, field in (("nan_in_last_bin", "linear_speed_likelihood"),
                        ("ade_over_history", "min_average_displacement_error"),
                        ("kinematic_validity_after_slicing", "linear_acceleration_likelihood"),
                        ("red_light_rate_all_types", "simulated_traffic_light_violation_rate")):
        assert score_features(replace(f, quirks=Quirks(**{name: False})))[field] != pytest.approx(base[field]), name
    fixed = score_features(replace(f, quirks=Quirks(ade_over_history=False)))
    assert fixed["min_average_displacement_error"] > base["min_average_displacement_error"]


# ----------------------------------------------------------------------------------------------------------------
# The spatial index is exact
# ----------------------------------------------------------------------------------------------------------------

def test_segment_index_equals_brute_force() -> None:
    rng = np.random.default_rng(3)
    lines = [np.cumsum(rng.normal(0, [2.0, 2.0, 0.3], (n, 3)), 0) + rng.uniform(-60, 60, (1, 3)) * [1, 1, 0.1]
             for n in rng.integers(2, 40, 30)]
    lines.append(np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [30.0, 30.0, 0.0]]))  # long segments
    seg = polyline_segments(lines)
    key = stretched_key(seg.start, seg.end)
    samples, owner, slack = segment_samples(seg.start.numpy(), seg.end.numpy(), 1.0, (1.0, 1.0, 3.0))
    points = torch.from_numpy(np.concatenate([rng.uniform(-80, 80, (3000, 3)) * [1, 1, 0.2],
                                              seg.start.numpy()[:200]]))  # + points exactly on vertices
    got = SegmentIndex(samples, owner, slack, key).nearest(points, k=2, scale=(1.0, 1.0, 3.0))
    all_keys = key(points, torch.arange(seg.num).expand(points.shape[0], -1))
    want = torch.where(all_keys <= all_keys.amin(1, keepdim=True), torch.arange(seg.num), seg.num).amin(1)
    assert torch.equal(got, want)


# ----------------------------------------------------------------------------------------------------------------
# Bad input
# ----------------------------------------------------------------------------------------------------------------

def _bad(case: str, change: str) -> tuple[Scene, dict[str, np.ndarray]]:
    scene, r = fixture(case)
    scene = Scene.from_arrays(scene.to_arrays())  # a copy: the cached fixture stays intact
    r = {k: v.copy() for k, v in r.items()}
    if change == "missing object":
        r = {"object_id": r["object_id"][1:], **{k: r[k][:, 1:] for k in ("x", "y", "z", "heading")}}
    elif change == "unknown id":
        r["object_id"][0] = 999_999
    elif change == "not simulated":
        late = scene.agent_id[~scene.agent_valid[:, scene.current_index]][0]
        r["object_id"][-1] = late
    elif change == "steps":
        r["y"] = r["y"][:, :, :79]
    elif change == "rollouts":
        r["z"] = r["z"][:2]
    elif change == "nan":
        r["heading"][1, 0, 5] = np.nan
    elif change == "no road edges":
        scene.map_type = np.where(scene.map_type == int(MapType.ROAD_EDGE_BOUNDARY),
                                  int(MapType.ROAD_LINE_BROKEN_SINGLE_WHITE), scene.map_type).astype(np.int16)
    elif change == "short scene":
        scene.timestamps, scene.signal_state = scene.timestamps[:-1], scene.signal_state[:-1]
        scene.agent_state, scene.agent_valid = scene.agent_state[:, :-1], scene.agent_valid[:, :-1]
    elif change == "predict invalid":
        scene.agent_valid = scene.agent_valid.copy()
        scene.agent_valid[scene.predict_index[0], scene.current_index] = False
    return scene, r


@pytest.mark.parametrize(("change", "field"), [
    ("missing object", "object_id"), ("unknown id", "object_id"), ("not simulated", "object_id"), ("steps", "y"),
    ("rollouts", "z"), ("nan", "heading"), ("no road edges", "map_type"), ("predict invalid", "predict_index"),
    ("short scene", "timestamps")])
def test_bad_input_raises(change: str, field: str) -> None:
    scene, r = _bad("invalid_frames", change)
    with pytest.raises(ValueError, match=f"scene 'invalid_frames', field '{field}'") as info:
        _score(scene, r)
    assert isinstance(info.value, SceneError) and info.value.field == field


def test_bad_object_ids_are_named() -> None:
    """Rollouts without the sim agent that has no valid future, or naming the late track, are refused by id."""
    scene, r = fixture("partly_valid")
    cur = scene.current_index
    no_future = scene.agent_id[scene.agent_valid[:, cur] & ~scene.agent_valid[:, cur + 1:].any(axis=1)][0]
    late = scene.agent_id[~scene.agent_valid[:, cur]][0]
    keep = r["object_id"] != no_future
    with pytest.raises(SceneError, match=rf"sim agents \[{no_future}\] are missing"):
        _score(scene, {"object_id": r["object_id"][keep], **{k: r[k][:, keep] for k in ("x", "y", "z", "heading")}})
    named = {**r, "object_id": np.where(keep, r["object_id"], late)}
    with pytest.raises(SceneError, match=rf"ids \[{late}\] are not valid at the current step"):
        _score(scene, named)


def test_unknown_config() -> None:
    scene, r = fixture("following")
    with pytest.raises(ValueError, match="unknown realism config"):
        _score(scene, r, config="2023")
