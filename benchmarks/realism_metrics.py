"""Speed and peak memory of arma's Sim Agents realism metrics on a WOMD-sized scenario, against the official code.

The scenario (built here): a 300 m × 300 m grid city of 3 × 3 four-lane roads — 310 map features
(lanes, intersection connectors, road edges, road lines, crosswalks), ~44 000 map points, 72
signals switching mid-horizon — with 63 simulated agents (50 vehicles, 8 pedestrians with per-step box
sizes, 5 cyclists; the SDC plus 8 tracks to predict are evaluated), some partly valid (5 leave at step 80,
8 at step 60, 5 are occluded for 3 steps, 5 have no valid step before step 5), a 64th track that appears
at step 30 (not simulated), and 32 rollouts × 80 steps (the log plus random-walk noise). The official
scores of this scene are committed (``tests/fixtures/realism/official_womd_sized.json``, checked by
tests/test_realism.py, which rebuilds the scene from this module).

arma's ``score_scenario`` (2025 config) runs in a subprocess of its own so that its peak resident
memory (ru_maxrss) is its own; the best of ``repeats`` calls is reported. The official time is
measured in the same run when the official venv exists (``/work/official-venv`` or
``ARMA_OFFICIAL_PYTHON``; ``--no-official`` skips it); otherwise the committed measurement
``benchmarks/realism_official_timing.json`` (and the committed official scores) is used, and the output
says which.

Run: ``.venv/bin/python benchmarks/realism_metrics.py [repeats] [threads] [--no-official] [--write-official]``
(defaults 3 and 1, score_scenario's default thread count; ``--write-official`` re-measures the official
(3-8 min, 3.4-8 GB) and rewrites the committed timing JSON and the scores fixture).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OFFICIAL_JSON = Path(__file__).with_name("realism_official_timing.json")
OFFICIAL_SCRIPT = ROOT / "scripts" / "official_realism_fixtures.py"
STEPS, CURRENT, DT = 91, 10, 0.1
ROADS = (-100.0, 0.0, 100.0)  # road axes, both directions
HALF = 150.0  # the map spans [-HALF, HALF]^2
LANES = (-5.55, -1.85, 1.85, 5.55)  # lane offsets from a road's axis (negative: the +direction side)
EDGE = 7.4  # road half-width
SPACING = 0.342  # m between map points
NUM_AGENTS, NUM_PEDESTRIANS, NUM_CYCLISTS, NUM_PREDICT, NUM_ROLLOUTS = 63, 8, 5, 8, 32
LATE_STEP = 30  # the extra track's first valid step
FIXTURE = ROOT / "tests" / "fixtures" / "realism" / "official_womd_sized.json"


def _segment(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(int(np.ceil(np.linalg.norm(b - a) / SPACING)) + 1, 2)
    return np.linspace(a, b, n)


def _blocks() -> list[tuple[float, float]]:
    """Stretches of a road between the crossing roads (and the map border)."""
    cuts = [-HALF] + [c for r in ROADS for c in (r - EDGE, r + EDGE)] + [HALF]
    return [(cuts[i], cuts[i + 1]) for i in range(0, len(cuts), 2)]


def city_map() -> tuple[list[tuple[int, np.ndarray]], list[tuple[int, np.ndarray, tuple[float, float]]]]:
    """(map_type, points [n, 2]) features and (feature index, green phase [91] bool, stop point) connectors."""
    features: list[tuple[int, np.ndarray]] = []
    connectors = []
    for vertical in (False, True):
        def pt(along: float, across: float, v: bool = vertical) -> np.ndarray:
            return np.array([across, along]) if v else np.array([along, across])
        for axis in ROADS:
            for lo, hi in _blocks():
                for off in LANES:  # lanes run +along on the negative-offset side (right-hand traffic)
                    a, b = (lo, hi) if off < 0 else (hi, lo)
                    sign = -1 if vertical else 1  # keep driving on the right in both orientations
                    features.append((2, _segment(pt(a, axis + sign * off), pt(b, axis + sign * off))))
                for side in (-1, 1):  # road on the left of each edge
                    a, b = (lo, hi) if side * (-1 if vertical else 1) < 0 else (hi, lo)
                    features.append((15, _segment(pt(a, axis + side * EDGE), pt(b, axis + side * EDGE))))
                for kind, off in ((12, 0.0), (6, -3.7), (6, 3.7)):
                    features.append((kind, _segment(pt(lo, axis + off), pt(hi, axis + off))))
            for cross in ROADS:  # straight connectors through each intersection, then crosswalks
                for off in LANES:
                    a, b = (cross - EDGE, cross + EDGE) if off < 0 else (cross + EDGE, cross - EDGE)
                    sign = -1 if vertical else 1
                    start, end = pt(a, axis + sign * off), pt(b, axis + sign * off)
                    green = np.zeros(STEPS, bool)
                    green[:50] = vertical
                    green[50:] = not vertical
                    connectors.append((len(features), green, (float(start[0]), float(start[1]))))
                    features.append((2, _segment(start, end)))
    for cx in ROADS:  # crosswalks on the two x-sides of every intersection, all four at the central one
        for cy in ROADS:
            sides = ((1, 0), (-1, 0), (0, 1), (0, -1)) if cx == cy == 0.0 else ((1, 0), (-1, 0))
            for dx, dy in sides:
                c = np.array([cx + dx * (EDGE + 2), cy + dy * (EDGE + 2)])
                u, v = np.array([dy, dx]) * EDGE, np.array([dx, dy]) * 1.5
                features.append((18, np.stack([c - u - v, c + u - v, c + u + v, c - u + v])))
    for x in (-50.0, 50.0):  # two speed bumps on the central east-west road
        features.append((19, np.array([[x, -7.0], [x + 1.0, -7.0], [x + 1.0, 7.0], [x, 7.0]])))
    return features, connectors


def city_scene():
    """The WOMD-sized scene (see the module docstring)."""
    from arma.data.scene import IdLists, Scene

    rng = np.random.default_rng(7)
    features, connectors = city_map()
    lanes = [(k, p) for k, (t, p) in enumerate(features) if t == 2 and len(p) > 60]
    t = (np.arange(STEPS) - CURRENT) * DT
    state = np.zeros((NUM_AGENTS + 1, STEPS, 9))
    types = np.ones(NUM_AGENTS + 1, np.int8)
    types[1:1 + NUM_PEDESTRIANS] = 2
    types[1 + NUM_PEDESTRIANS:1 + NUM_PEDESTRIANS + NUM_CYCLISTS] = 3
    sizes = {1: (4.6, 2.0, 1.7), 2: (0.7, 0.7, 1.8), 3: (1.9, 0.8, 1.7)}
    placed: list[np.ndarray] = []
    for i in range(NUM_AGENTS + 1):  # the last one is the late track
        while True:  # a lane position at least 8 m from every agent placed so far
            k, pts = lanes[rng.integers(len(lanes))]
            j = rng.integers(5, len(pts) - 5)
            if all(np.linalg.norm(pts[j] - p) >= 8.0 for p in placed):
                break
        placed.append(pts[j])
        direction = pts[j + 1] - pts[j]
        heading = float(np.arctan2(direction[1], direction[0]))
        speed = {1: rng.uniform(0, 14), 2: rng.uniform(0.5, 1.8), 3: rng.uniform(3, 7)}[int(types[i])]
        lateral = np.array([-np.sin(heading), np.cos(heading)])
        sidewalk = -3.35 if types[i] == 2 else 0.0  # pedestrians walk 3.35 m to the right of a lane
        start = pts[j] + lateral * sidewalk + rng.normal(0, 0.2, 2)
        state[i, :, 0] = start[0] + np.cos(heading) * speed * t
        state[i, :, 1] = start[1] + np.sin(heading) * speed * t
        state[i, :, 2] = sizes[int(types[i])][2] / 2  # box centre above the ground (the map's z = 0)
        state[i, :, 3] = heading
        state[i, :, 4], state[i, :, 5] = speed * np.cos(heading), speed * np.sin(heading)
        state[i, :, 6:9] = sizes[int(types[i])]
    pedestrians = slice(1, 1 + NUM_PEDESTRIANS)
    wobble = 1 + 0.2 * np.sin(np.arange(STEPS)[None, :, None] * rng.uniform(0.1, 0.5, (NUM_PEDESTRIANS, 1, 3)))
    state[pedestrians, :, 6:9] *= wobble  # WOMD pedestrian boxes change size from step to step
    valid = np.ones((NUM_AGENTS + 1, STEPS), bool)
    valid[50:55, 80:] = False  # leave at step 80 (80 valid steps)
    valid[55:NUM_AGENTS, 60:] = False  # leave at step 60
    valid[40:45, 40:43] = False  # occluded for 3 steps (88 valid steps)
    valid[45:50, :5] = False  # appear at step 5
    valid[NUM_AGENTS, :LATE_STEP] = False  # appears at step 30: not simulated
    state[~valid] = 0.0  # as arma's WOMD reader stores invalid states
    k = len(features)
    counts = [len(p) for _, p in features]
    points = np.zeros((sum(counts), 3))
    points[:, :2] = np.concatenate([p for _, p in features])
    signal_state = np.stack([np.where(g, 6, 4) for _, g, _ in connectors], axis=1).astype(np.int8)
    scene = Scene(
        scenario_id="womd_sized", timestamps=np.arange(STEPS) * DT, current_index=CURRENT,
        agent_id=(np.arange(NUM_AGENTS + 1) + 1000).astype(np.int64), agent_type=types,
        agent_state=state.astype(np.float32), agent_valid=valid, ego_index=0,
        predict_index=np.asarray([*rng.choice(np.arange(1, 40), NUM_PREDICT - 2, replace=False), 41, 52], np.int64),
        interest_index=np.zeros(0, np.int64), map_points=points.astype(np.float32),
        map_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        map_id=(np.arange(k) + 1).astype(np.int64), map_type=np.asarray([f[0] for f in features], np.int16),
        map_speed_limit=np.zeros(k, np.float32), map_entry=IdLists.empty(k), map_exit=IdLists.empty(k),
        map_left=IdLists.empty(k), map_right=IdLists.empty(k), map_stop_lanes=IdLists.empty(k),
        signal_lane_id=np.asarray([c[0] + 1 for c in connectors], np.int64), signal_state=signal_state,
        signal_stop_point=np.asarray([[*c[2], 0.0] for c in connectors], np.float32),
    )
    return scene.validate()


def city_rollouts(scene) -> dict[str, np.ndarray]:
    """32 rollouts: each simulated agent's log future with speed jitter and random-walk noise."""
    rng = np.random.default_rng(8)
    idx = np.flatnonzero(scene.agent_valid[:, CURRENT])
    cur = scene.agent_state[idx, CURRENT].astype(np.float64)  # [A, 9]
    speed = np.hypot(cur[:, 4], cur[:, 5])[None, :, None] * rng.uniform(0.7, 1.3, (NUM_ROLLOUTS, idx.size, 1))
    heading = cur[None, :, 3, None] + np.cumsum(rng.normal(0, 0.01, (NUM_ROLLOUTS, idx.size, 80)), axis=-1)
    step = speed * DT
    x = cur[None, :, 0, None] + np.cumsum(step * np.cos(heading), axis=-1)
    y = cur[None, :, 1, None] + np.cumsum(step * np.sin(heading), axis=-1)
    z = np.broadcast_to(cur[None, :, 2, None], x.shape)
    return {"object_id": scene.agent_id[idx], "x": x.astype(np.float32), "y": y.astype(np.float32),
            "z": z.astype(np.float32), "heading": np.angle(np.exp(1j * heading)).astype(np.float32)}


def worker(repeats: int, threads: int) -> None:
    """Time arma's score_scenario (best of ``repeats``, ``threads`` torch threads) in this process; print JSON."""
    sys.path.insert(0, str(ROOT / "src"))
    from arma.metrics.realism import score_scenario

    scene = city_scene()
    rolls = city_rollouts(scene)
    baseline = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    best, best_cpu, result = float("inf"), float("inf"), {}
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        result = score_scenario(scene, rolls["object_id"], rolls["x"], rolls["y"], rolls["z"], rolls["heading"],
                                threads=threads)
        best, best_cpu = min(best, time.perf_counter() - start), min(best_cpu, time.process_time() - cpu)
    print(json.dumps({"seconds": best, "cpu_seconds": best_cpu, "rss_before_mb": baseline,
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                      "threads": threads, "metrics": result}))


def official_python() -> str | None:
    path = os.environ.get("ARMA_OFFICIAL_PYTHON", "/work/official-venv/bin/python")
    return path if Path(path).exists() else None


def measure_official(python: str) -> dict:
    """Score the scene once with the official code (its own venv, a subprocess); its seconds and peak RSS."""
    sys.path.insert(0, str(ROOT / "src"))
    from arma.data.womd.to_proto import scene_to_scenario

    scene = city_scene()
    with tempfile.TemporaryDirectory() as tmp:
        pb, npz = Path(tmp) / "scene.pb", Path(tmp) / "rollouts.npz"
        pb.write_bytes(scene_to_scenario(scene).SerializeToString())
        np.savez(npz, **city_rollouts(scene))
        proc = subprocess.run([python, str(OFFICIAL_SCRIPT), "--time", str(pb), str(npz)], capture_output=True,
                              text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def describe(scene) -> str:
    from arma.data.codes import is_road_edge

    edges = int(np.diff(scene.map_offsets)[is_road_edge(scene.map_type)].sum())
    sim = int(scene.agent_valid[:, CURRENT].sum())
    return (f"{sim} simulated agents, {scene.predict_index.size + 1} evaluated, {scene.num_map_features} map features, "
            f"{scene.map_points.shape[0]} map points ({edges} on road edges), {scene.signal_lane_id.size} signals, "
            f"{NUM_ROLLOUTS} rollouts x 80 steps")


def fingerprint(scene, rolls: dict[str, np.ndarray]) -> dict[str, float]:
    """Sums that change when the generated scene or rollouts do (the committed official scores are then stale)."""
    arrays = {"agent_state": scene.agent_state, "agent_valid": scene.agent_valid, "map_points": scene.map_points,
              **{k: rolls[k] for k in ("x", "y", "heading")}}
    return {k: float(np.abs(v.astype(np.float64)).sum()) for k, v in arrays.items()}


def machine() -> str:
    """The CPU model (lscpu's "Model name") and core count."""
    names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
             if line.startswith("model name")] if Path("/proc/cpuinfo").exists() else []
    return f"{names[0] if names else platform.processor() or platform.machine()}, {os.cpu_count()} cores"


def write_official(official: dict) -> None:
    """Commit a fresh official measurement: the timing JSON and the scores fixture of tests/test_realism.py."""
    scene = city_scene()
    OFFICIAL_JSON.write_text(json.dumps({
        "seconds": round(official["seconds"], 1), "cpu_seconds": round(official["cpu_seconds"], 1),
        "peak_rss_mb": round(official["peak_rss_mb"]), "load_average_after": round(os.getloadavg()[0], 2),
        "metametric": official["metrics"]["metametric"], "scene": describe(scene),
        "package": "waymo-open-dataset-tf-2-12-0==1.6.7 (TF 2.13, CPU)", "config": "2025", "machine": machine(),
        "date": datetime.date.today().isoformat()}, indent=1) + "\n")
    FIXTURE.write_text(json.dumps({
        "scene": describe(scene), "generator": "benchmarks/realism_metrics.py city_scene() + city_rollouts()",
        "fingerprint": fingerprint(scene, city_rollouts(scene)), "configs": official["configs"],
        "source": {"package": "waymo-open-dataset-tf-2-12-0==1.6.7", "date": datetime.date.today().isoformat(),
                   "command": "benchmarks/realism_metrics.py 1 --write-official"}}, indent=1, sort_keys=True) + "\n")


def largest_deviation(ours: dict[str, float], official: dict[str, float]) -> float:
    return max(abs(v - ours[k]) for k, v in official.items() if k in ours)


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if "--worker" in sys.argv:
        worker(int(args[0]), int(args[1]))
        return
    repeats = int(args[0]) if args else 3
    threads = int(args[1]) if len(args) > 1 else 1
    sys.path.insert(0, str(ROOT / "src"))
    print(f"scene: {describe(city_scene())}; CPU: {machine()}")
    proc = subprocess.run([sys.executable, __file__, "--worker", str(repeats), str(threads)], capture_output=True,
                          text=True, check=True)
    ours = json.loads(proc.stdout.strip().splitlines()[-1])
    print(f"arma: {ours['seconds']:.3f} s wall, {ours['cpu_seconds']:.3f} s CPU (best of {repeats}, "
          f"{ours['threads']} threads), peak RSS "
          f"{ours['peak_rss_mb']:.0f} MB ({ours['peak_rss_mb'] - ours['rss_before_mb']:.0f} MB above the process "
          f"before scoring); metametric {ours['metrics']['metametric']:.6f}")
    python = None if "--no-official" in sys.argv else official_python()
    if python:
        official = measure_official(python)
        source = f"measured now with {python}"
        if "--write-official" in sys.argv:
            write_official(official)
        scores = official["configs"]["2025"]
    else:
        official = json.loads(OFFICIAL_JSON.read_text())
        source = f"committed measurement {OFFICIAL_JSON.name} ({official['machine']}, {official['date']})"
        scores = json.loads(FIXTURE.read_text())["configs"]["2025"]
    print(f"official metametric {scores['metametric']:.6f} ({source}); largest |arma - official| over all "
          f"{len(scores)} fields and buckets (2025): {largest_deviation(ours['metrics'], scores):.2e}")
    print(f"official: {official['seconds']:.1f} s wall, {official['cpu_seconds']:.1f} s CPU, peak RSS "
          f"{official['peak_rss_mb']:.0f} MB — {source}")
    print(f"speed-up: {official['seconds'] / ours['seconds']:.0f}x wall, "
          f"{official['cpu_seconds'] / ours['cpu_seconds']:.0f}x CPU (load average now {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
