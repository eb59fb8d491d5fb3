"""Build the realism-metric fixtures and score them with the official Waymo code.

Two halves in one file, run by two interpreters:

* in arma's venv (default): build small hand-made scenes + rollouts, write them to
  ``tests/fixtures/realism/<case>.npz``, serialize each scene as a Scenario proto (arma's
  ``to_proto``) into a temporary folder, run the official half there and commit its answers
  to ``tests/fixtures/realism/official.json``;
* in the official venv (``--official DIR``): read ``DIR/<case>.scenario.pb`` and
  ``DIR/<case>.rollouts.npz`` with the official package's own protos (never arma's: the two
  sets of generated protos conflict in one process), score every case with the 2024 and 2025
  configs, and write ``DIR/official.json`` (and each case's per-step distance to the nearest object,
  log and rollouts, to ``DIR/official_features.npz``); ``--geometry OUT.npz`` runs the official feature
  functions (road-edge distance, box distance, time to collision, nearest lane) on random
  inputs it generates and writes inputs + outputs (``tests/fixtures/realism/official_geometry.npz``);
  ``--time PB NPZ`` times one scenario and scores it with both configs (``benchmarks/realism_metrics.py
  --write-official`` uses it to write ``tests/fixtures/realism/official_womd_sized.json``).

The hand-made geometry nudges every agent by a few mm so that no distance sits exactly on a
histogram edge, where the official float32 arithmetic and arma's float64 can round apart.

Commands (the official venv: ``python3.11 -m venv /work/official-venv &&
/work/official-venv/bin/pip install waymo-open-dataset-tf-2-12-0==1.6.7``, ~72 s, 2.8 GB)::

    .venv/bin/python scripts/official_realism_fixtures.py            # build + score + write all fixtures (~75 s)
    .venv/bin/python benchmarks/realism_metrics.py 1 --write-official   # the WOMD-sized scene (3-8 min, 3.4-8 GB)
    .venv/bin/python scripts/official_realism_fixtures.py --keep /tmp/realism   # also keep the .pb inputs
    /work/official-venv/bin/python scripts/official_realism_fixtures.py --official /tmp/realism
    /work/official-venv/bin/python scripts/official_realism_fixtures.py --geometry /tmp/geometry.npz

``ARMA_OFFICIAL_PYTHON`` overrides the official interpreter (default /work/official-venv/bin/python). The
committed fixtures were made on 2026-12-24 with ``ARMA_OFFICIAL_PYTHON=/tmp/waymo-venv/bin/python nice -n 5``
before each of the first two commands.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "realism"
OFFICIAL_PYTHON = os.environ.get("ARMA_OFFICIAL_PYTHON", "/work/official-venv/bin/python")
CONFIG_FILES = {"2024": "challenge_2024_config.textproto", "2025": "challenge_2025_sim_agents_config.textproto"}
BUCKET_FIELDS = ("realism_meta_metric", "kinematic_metrics", "interactive_metrics", "map_based_metrics", "min_ade")


# ---------------------------------------------------------------------------------------------------------------
# Official half (official venv; numpy + waymo_open_dataset only)
# ---------------------------------------------------------------------------------------------------------------

def _official_modules() -> dict:
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    from google.protobuf import text_format
    from waymo_open_dataset.protos import scenario_pb2, sim_agents_metrics_pb2, sim_agents_submission_pb2
    from waymo_open_dataset.utils.sim_agents import submission_specs
    from waymo_open_dataset.wdl_limited.sim_agents_metrics import metric_features, metrics

    folder = Path(metrics.__file__).parent
    configs = {}
    for year, name in CONFIG_FILES.items():
        config = sim_agents_metrics_pb2.SimAgentMetricsConfig()
        text_format.Parse((folder / name).read_text(), config)
        configs[year] = config
    return {"scenario_pb2": scenario_pb2, "submission_pb2": sim_agents_submission_pb2, "metrics": metrics,
            "metric_features": metric_features, "challenge": submission_specs.ChallengeType.SIM_AGENTS,
            "configs": configs}


def _official_inputs(m: dict, pb: Path, npz: Path) -> tuple:
    scenario = m["scenario_pb2"].Scenario.FromString(pb.read_bytes())
    with np.load(npz) as z:
        ids, x, y, zz, h = (z[k] for k in ("object_id", "x", "y", "z", "heading"))
    pb2 = m["submission_pb2"]
    joints = [pb2.JointScene(simulated_trajectories=[
        pb2.SimulatedTrajectory(object_id=int(ids[a]), center_x=x[r, a].tolist(), center_y=y[r, a].tolist(),
                                center_z=zz[r, a].tolist(), heading=h[r, a].tolist()) for a in range(ids.size)])
        for r in range(x.shape[0])]
    return scenario, pb2.ScenarioRollouts(scenario_id=scenario.scenario_id, joint_scenes=joints)


def _fields(message: object) -> dict[str, float]:
    return {f.name: float(getattr(message, f.name)) for f in message.DESCRIPTOR.fields if f.name != "scenario_id"}


def official_main(folder: Path) -> None:
    """Score every ``<case>.scenario.pb`` of ``folder`` with both configs; write ``official.json``."""
    m = _official_modules()
    cases = sorted(p.name[:-len(".scenario.pb")] for p in folder.glob("*.scenario.pb"))
    results: dict = {"cases": {}, "aggregate": {}}
    per_config: dict[str, list] = {year: [] for year in CONFIG_FILES}
    features = {}
    for case in cases:
        scenario, rollouts = _official_inputs(m, folder / f"{case}.scenario.pb", folder / f"{case}.rollouts.npz")
        log_f, sim_f = m["metric_features"].compute_scenario_rollouts_features(scenario, rollouts, m["challenge"])
        features[f"{case}/distance_to_nearest_object"] = np.concatenate(  # [1 + R, E, 80]: the log, then rollouts
            [log_f.distance_to_nearest_object.numpy(), sim_f.distance_to_nearest_object.numpy()])
        results["cases"][case] = {}
        for year, config in m["configs"].items():
            metrics = m["metrics"].compute_scenario_metrics_for_features_bundle(config, scenario.scenario_id, log_f,
                                                                                 sim_f)
            per_config[year].append(metrics)
            bucketed = m["metrics"].aggregate_metrics_to_buckets(config, metrics)
            results["cases"][case][year] = {**_fields(metrics), **_fields(bucketed)}
        print(f"{case}: 2025 metametric {results['cases'][case]['2025']['metametric']:.6f}", flush=True)
    for year, config in m["configs"].items():
        mean = m["metrics"].aggregate_scenario_metrics(per_config[year])
        results["aggregate"][year] = {**_fields(mean), **_fields(m["metrics"].aggregate_metrics_to_buckets(config,
                                                                                                          mean))}
    (folder / "official.json").write_text(json.dumps(results, indent=1, sort_keys=True))
    np.savez_compressed(folder / "official_features.npz", **features)


def official_time(pb: Path, npz: Path, config: str = "2025") -> None:
    """Print JSON {seconds, cpu_seconds, peak_rss_mb, metrics, configs} of the official metric on one scenario.

    The time is compute_scenario_metrics_for_bundle's (features + the ``config`` scores); ``configs`` holds
    every field and bucket under both configs, scored from the same features.
    """
    m = _official_modules()
    scenario, rollouts = _official_inputs(m, pb, npz)
    start, cpu = time.perf_counter(), time.process_time()
    log_f, sim_f = m["metric_features"].compute_scenario_rollouts_features(scenario, rollouts, m["challenge"])
    metrics = m["metrics"].compute_scenario_metrics_for_features_bundle(m["configs"][config], scenario.scenario_id,
                                                                         log_f, sim_f)
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    configs = {}
    for year, cfg in m["configs"].items():
        scored = m["metrics"].compute_scenario_metrics_for_features_bundle(cfg, scenario.scenario_id, log_f, sim_f)
        configs[year] = {**_fields(scored), **_fields(m["metrics"].aggregate_metrics_to_buckets(cfg, scored))}
    print(json.dumps({"seconds": seconds, "cpu_seconds": cpu, "metrics": _fields(metrics), "configs": configs,
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def geometry_inputs(seed: int = 5) -> dict[str, np.ndarray]:
    """Random feature-level inputs (numpy only): road-edge polylines + query points, box pairs, TTC scenes, lanes."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, 90)
    star = np.stack([(12 + 6 * (np.arange(90) % 2)) * np.cos(t), (12 + 6 * (np.arange(90) % 2)) * np.sin(t),
                     0.2 * np.sin(3 * t)], 1)  # closed, spiky, the longest: it wraps around its ends
    star[-1] = star[0] + [0.3, 0.2, 0.0]
    hairpin = np.array([[-30, -25, 0], [-5, -25, 0], [-30, -24, 0], [-30, -15, 0.1], [-20, -14, 0.1], [-29, -13, 0]])
    square = np.array([[25, 25, 0], [25, 35, 0], [35, 35, 0], [35, 25, 0], [25, 25.4, 0]])  # closed, short: no wrap
    overpass = np.array([[-40, 5, 5.0], [40, 6, 5.5]])
    under = np.array([[40, 4, 0.0], [-40, 3, 0.0]])
    lines = [star, hairpin, square, overpass, under]
    vertices = np.concatenate(lines)
    near = vertices[rng.integers(len(vertices), size=600)] + rng.normal(0, 1.0, (600, 3)) * [1, 1, 0.2]
    points = np.concatenate([rng.uniform([-45, -40, -0.5], [45, 45, 6.0], (1400, 3)), near])
    edges = np.concatenate(lines)
    edge_offsets = np.cumsum([0] + [len(p) for p in lines])
    # Box pairs: centres within 8 m, any headings, any sizes.
    boxes = np.concatenate([rng.uniform(-8, 8, (600, 2)), rng.uniform(-np.pi, np.pi, (600, 1)),
                            rng.uniform(0.5, 6, (600, 1)), rng.uniform(0.5, 2.5, (600, 1))], 1)
    boxes = np.stack([np.zeros_like(boxes), boxes])  # [2, P, 5]: box 0 at the origin, heading 0 ...
    boxes[0, :, 2] = rng.uniform(-np.pi, np.pi, 600)  # ... with its own heading
    boxes[0, :, 3:] = rng.uniform(0.5, 6, (600, 2))
    # TTC: an eastbound and a westbound platoon (headings near 0 and near +-pi, where the official does not
    # wrap heading differences) of 5 cars 8-12 m apart at different speeds, gaps in validity, over 40 steps.
    base = np.repeat([0.0, np.pi], 5)
    heading = np.angle(np.exp(1j * (base[:, None] + rng.normal(0, 0.06, (10, 40)))))
    speed = rng.uniform(4, 14, (10, 1))
    start = np.concatenate([np.cumsum(rng.uniform(8, 12, 5)), -np.cumsum(rng.uniform(8, 12, 5))])[:, None]
    x = start + np.cumsum(speed * np.cos(heading) * 0.1, 1)
    y = np.repeat([0.0, 3.5], 5)[:, None] + rng.normal(0, 0.2, (10, 40))
    ttc_valid = rng.random((10, 40)) > 0.05
    ttc = np.stack([x, y, heading, np.repeat(rng.uniform(3, 5, (10, 1)), 40, 1),
                    np.repeat(rng.uniform(1.5, 2.2, (10, 1)), 40, 1)])  # [5, 10, 40]
    # Lanes of different lengths (padding segments) and points near their starts and ends.
    lane_lines = [np.stack([np.linspace(0, 50, n), np.full(n, 3.5 * i)], 1) + [100 * (i % 2), 0]
                  for i, n in enumerate((11, 26, 6, 51, 3))]
    ends = np.concatenate([p[[0, -1]] for p in lane_lines])
    lane_points = np.concatenate([rng.uniform([-10, -5], [160, 20], (500, 2)),
                                  ends[rng.integers(len(ends), size=300)] + rng.normal(0, 1.5, (300, 2))])
    return {"edges": edges, "edge_offsets": edge_offsets, "edge_points": points, "boxes": boxes, "ttc": ttc,
            "ttc_valid": ttc_valid, "lanes": np.concatenate(lane_lines),
            "lane_offsets": np.cumsum([0] + [len(p) for p in lane_lines]), "lane_points": lane_points}


def official_geometry(out: Path) -> None:
    """Official values of the feature functions on geometry_inputs(); written with the inputs to ``out`` (npz)."""
    _official_modules()
    import tensorflow as tf
    from waymo_open_dataset.protos import map_pb2
    from waymo_open_dataset.wdl_limited.sim_agents_metrics import (
        interaction_features,
        map_metric_features,
        traffic_light_features,
    )

    g = geometry_inputs()

    def f32(a: np.ndarray) -> object:
        return tf.constant(a, tf.float32)

    def polylines(points: np.ndarray, offsets: np.ndarray) -> list:
        return [[map_pb2.MapPoint(x=p[0], y=p[1], z=p[2] if p.size > 2 else 0.0) for p in points[a:b]]
                for a, b in zip(offsets[:-1], offsets[1:], strict=True)]

    edges = polylines(g["edges"], g["edge_offsets"])
    tensor, _ = map_metric_features.tensorize_polylines(edges)
    edge_distance = map_metric_features._compute_signed_distance_to_polylines(
        xyzs=f32(g["edge_points"]), polylines=tensor, is_polyline_cyclic=map_metric_features._check_polyline_cycles(
            edges), z_stretch=map_metric_features._Z_STRETCH_FACTOR).numpy()
    b = g["boxes"]
    box_distance = interaction_features.compute_distance_to_nearest_object(
        center_x=f32(b[..., 0]), center_y=f32(b[..., 1]), center_z=f32(np.zeros(b.shape[:2])), length=f32(b[..., 3]),
        width=f32(b[..., 4]), height=f32(np.ones(b.shape[:2])), heading=f32(b[..., 2]),
        valid=tf.constant(np.ones(b.shape[:2], bool)), evaluated_object_mask=tf.constant([True, False])).numpy()[0]
    t = g["ttc"]
    ttc = interaction_features.compute_time_to_collision_with_object_in_front(
        center_x=f32(t[0]), center_y=f32(t[1]), length=f32(t[3]), width=f32(t[4]), heading=f32(t[2]),
        valid=tf.constant(g["ttc_valid"]), evaluated_object_mask=tf.constant(np.arange(10) % 2 == 0),
        seconds_per_step=0.1).numpy()
    lanes = polylines(g["lanes"], g["lane_offsets"])
    lane_tensor, _ = map_metric_features.tensorize_polylines(lanes)
    nearest_lane = traffic_light_features._get_nearest_lane_segment_index(
        xy=f32(g["lane_points"]), lane_xyz_valid=lane_tensor[tf.newaxis]).numpy()[:, 0]
    np.savez_compressed(out, **g, edge_distance=edge_distance, box_distance=box_distance, ttc_out=ttc,
                        nearest_lane=nearest_lane)


# ---------------------------------------------------------------------------------------------------------------
# arma half: hand-made scenes
# ---------------------------------------------------------------------------------------------------------------

STEPS, CURRENT, DT = 91, 10, 0.1
SIZES = {1: (4.5, 2.0, 1.6), 2: (0.8, 0.8, 1.8), 3: (1.8, 0.7, 1.7), 4: (1.2, 0.9, 1.0)}  # type -> l, w, h


class SceneBuilder:
    """Collects agents, map features and signals of one hand-made scene."""

    def __init__(self, scenario_id: str, origin: tuple[float, float] = (0.0, 0.0)):
        self.scenario_id = scenario_id
        self.origin = np.asarray(origin, np.float64)  # added to every coordinate
        self.states: list[np.ndarray] = []
        self.valid: list[np.ndarray] = []
        self.types: list[int] = []
        self.features: list[tuple[int, np.ndarray]] = []
        self.signal_rows: list[tuple[int, np.ndarray, tuple[float, float]]] = []

    def feature(self, map_type: int, points: np.ndarray) -> int:
        """Add a map feature (points [n, 2] or [n, 3]); returns its id."""
        pts = np.zeros((len(points), 3))
        pts[:, :points.shape[1]] = points
        pts[:, :2] += self.origin
        self.features.append((map_type, pts))
        return 100 + len(self.features) - 1

    def agent(self, kind: int, x: np.ndarray, y: np.ndarray, heading: np.ndarray, valid: np.ndarray | None = None,
              z: float = 0.0, dims: np.ndarray | None = None, fill: float | None = -1.0) -> int:
        """Add an agent from per-step x, y, heading [91] (box sizes [91, 3] or its type's).

        Invalid steps are set to ``fill`` (None: they keep the trajectory, so that an object counted while
        invalid would be near the others).

        Each agent is nudged by a few mm so that no distance of the hand-made geometry sits exactly on a
        histogram edge, where the official float32 arithmetic and ours may round to different bins.
        """
        nudge = 0.0173 * (len(self.types) + 1), 0.0071 * (len(self.types) + 1)
        state = np.zeros((STEPS, 9))
        state[:, 0], state[:, 1], state[:, 2] = x + self.origin[0] + nudge[0], y + self.origin[1] + nudge[1], z
        state[:, 3] = np.angle(np.exp(1j * heading))
        state[:, 4], state[:, 5] = np.gradient(x, DT), np.gradient(y, DT)
        state[:, 6:9] = SIZES[kind] if dims is None else dims
        ok = np.ones(STEPS, bool) if valid is None else valid
        if fill is not None:
            state[~ok] = fill
        self.states.append(state)
        self.valid.append(ok)
        self.types.append(kind)
        return len(self.types) - 1

    def signal(self, lane_id: int, states: np.ndarray, stop_point: tuple[float, float]) -> None:
        self.signal_rows.append((lane_id, states, (stop_point[0] + self.origin[0], stop_point[1] + self.origin[1])))

    def build(self, ego: int, predict: list[int]):
        from arma.data.scene import IdLists, Scene

        counts = [len(p) for _, p in self.features]
        k = len(self.features)
        scene = Scene(
            scenario_id=self.scenario_id,
            timestamps=np.arange(STEPS) * DT,
            current_index=CURRENT,
            agent_id=(np.arange(len(self.types)) * 3 + 11).astype(np.int64),
            agent_type=np.asarray(self.types, np.int8),
            agent_state=np.stack(self.states).astype(np.float32),
            agent_valid=np.stack(self.valid),
            ego_index=ego,
            predict_index=np.asarray(predict, np.int64),
            interest_index=np.zeros(0, np.int64),
            map_points=np.concatenate([p for _, p in self.features]).astype(np.float32),
            map_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            map_id=(100 + np.arange(k)).astype(np.int64),
            map_type=np.asarray([t for t, _ in self.features], np.int16),
            map_speed_limit=np.zeros(k, np.float32),
            map_entry=IdLists.empty(k), map_exit=IdLists.empty(k), map_left=IdLists.empty(k),
            map_right=IdLists.empty(k), map_stop_lanes=IdLists.empty(k),
            signal_lane_id=np.asarray([r[0] for r in self.signal_rows], np.int64),
            signal_state=np.stack([r[1] for r in self.signal_rows], axis=1).astype(np.int8)
            if self.signal_rows else np.zeros((STEPS, 0), np.int8),
            signal_stop_point=np.asarray([[*r[2], 0.0] for r in self.signal_rows], np.float32).reshape(-1, 3),
        )
        return scene.validate()


def line(x0: float, y0: float, x1: float, y1: float, n: int) -> np.ndarray:
    return np.stack([np.linspace(x0, x1, n), np.linspace(y0, y1, n)], axis=1)


def straight_road(b: SceneBuilder, lanes: int, x0: float = -60.0, x1: float = 260.0, width: float = 3.7,
                  points: int = 41) -> list[int]:
    """Lanes along +x at y = 0, 3.7, ...; road edges below (heading +x) and above (heading -x)."""
    ids = [b.feature(2, line(x0, i * width, x1, i * width, points)) for i in range(lanes)]
    low, high = -width / 2 - 0.137, (lanes - 0.5) * width + 0.161
    b.feature(15, line(x0, low, x1, low, points))
    b.feature(15, line(x1, high, x0, high, points))
    b.feature(6, line(x0, width / 2, x1, width / 2, points))
    return ids


def drive(x0: float, y0: float, heading: float, speed: float, accel: float = 0.0, yaw_rate: float = 0.0,
          min_speed: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-step x, y, heading [91] through (x0, y0, heading) at the current step: constant acceleration (speed
    floored at ``min_speed`` in the future) and yaw rate, integrated forwards and backwards from there."""
    x, y, h, v = np.zeros(STEPS), np.zeros(STEPS), np.zeros(STEPS), np.zeros(STEPS)
    x[CURRENT], y[CURRENT], h[CURRENT], v[CURRENT] = x0, y0, heading, speed
    for t in range(CURRENT + 1, STEPS):
        h[t] = h[t - 1] + yaw_rate * DT
        v[t] = max(v[t - 1] + accel * DT, min_speed)
        x[t] = x[t - 1] + v[t] * np.cos(h[t]) * DT
        y[t] = y[t - 1] + v[t] * np.sin(h[t]) * DT
    for t in range(CURRENT - 1, -1, -1):
        x[t] = x[t + 1] - v[t + 1] * np.cos(h[t + 1]) * DT
        y[t] = y[t + 1] - v[t + 1] * np.sin(h[t + 1]) * DT
        h[t] = h[t + 1] - yaw_rate * DT
        v[t] = v[t + 1] - accel * DT
    return x, y, h


def noisy(scene, rng: np.random.Generator, rollouts: int, sigma: float = 0.05, heading_sigma: float = 0.01,
          speed_jitter: float = 0.0) -> dict[str, np.ndarray]:
    """Rollouts: the logged future (held at the last valid pose where invalid) plus random-walk noise."""
    valid_now = scene.agent_valid[:, CURRENT]
    idx = np.flatnonzero(valid_now)
    state = scene.agent_state[idx].astype(np.float64)  # [A, 91, 9]
    valid = scene.agent_valid[idx]
    fut = state[:, CURRENT:].copy()  # [A, 81, 9], step 0 = current
    for a in range(idx.size):  # hold the last valid pose over invalid steps
        for t in range(1, fut.shape[1]):
            if not valid[a, CURRENT + t]:
                fut[a, t] = fut[a, t - 1]
    out = {k: np.zeros((rollouts, idx.size, 80)) for k in ("x", "y", "z", "heading")}
    for r in range(rollouts):
        scale = 1.0 + speed_jitter * rng.uniform(-1, 1, size=(idx.size, 1))
        for c, name in ((0, "x"), (1, "y"), (2, "z")):
            rel = (fut[:, 1:, c] - fut[:, :1, c]) * scale
            walk = np.cumsum(rng.normal(0, sigma, size=rel.shape), axis=1) if c < 2 else 0.0
            out[name][r] = fut[:, :1, c] + rel + walk
        out["heading"][r] = np.angle(np.exp(1j * (fut[:, 1:, 3] + np.cumsum(
            rng.normal(0, heading_sigma, size=(idx.size, 80)), axis=1))))
    return {"object_id": scene.agent_id[idx], **{k: v.astype(np.float32) for k, v in out.items()}}


def case_following(rng: np.random.Generator, replay: bool = False) -> tuple:
    b = SceneBuilder("following" if not replay else "log_replay")
    straight_road(b, lanes=2)
    for x0, v, a in ((0.0, 10.0, 0.0), (14.0, 10.5, -0.3), (28.0, 9.0, 0.3), (42.0, 9.8, 0.0)):
        b.agent(1, *drive(x0, 0.0, 0.0, v, accel=a))
    b.agent(1, *drive(-20.0, 3.7, 0.0, 11.0))
    b.agent(2, *drive(20.0, 7.5, 0.0, 1.4))  # pedestrian on the sidewalk, beyond the road edge
    b.agent(3, *drive(40.0, 3.9, 0.0, 5.0, yaw_rate=0.01))
    scene = b.build(ego=0, predict=[1, 2, 5, 6])
    if replay:
        return scene, noisy(scene, rng, 4, sigma=0.0, heading_sigma=0.0)
    return scene, noisy(scene, rng, 8, sigma=0.08, heading_sigma=0.01, speed_jitter=0.25)


def case_collision(rng: np.random.Generator) -> tuple:
    b = SceneBuilder("collision")
    straight_road(b, lanes=2)
    b.agent(1, *drive(30.0, 0.0, 0.0, 0.0))  # parked ahead
    b.agent(1, *drive(0.0, 0.0, 0.0, 8.0, accel=-2.6))  # brakes to stop behind it in the log
    b.agent(1, *drive(10.0, 3.7, 0.0, 9.0))
    b.agent(2, *drive(60.0, -3.0, np.pi / 2, 1.2))  # pedestrian crossing
    scene = b.build(ego=1, predict=[0, 2, 3])
    rolls = noisy(scene, rng, 8, sigma=0.03)
    cur = scene.agent_state[1, CURRENT]
    for r in range(0, 8, 2):  # every other rollout keeps its speed and rear-ends the parked car
        t = np.arange(1, 81) * DT
        rolls["x"][r, 1] = cur[0] + 8.0 * t
    return scene, rolls


def case_offroad_ring(rng: np.random.Generator) -> tuple:
    """A ring road (closed edges; the outer one is the longest polyline) and rollouts that go straight."""
    b = SceneBuilder("offroad_ring")
    radius, half = 60.0, 5.5
    th_out = np.linspace(-np.pi / 2, 1.5 * np.pi, 121)  # closed, counter-clockwise: road on the left (inside)
    th_in = np.linspace(1.5 * np.pi, -np.pi / 2, 81)  # closed, clockwise: road on the left (outside)
    b.feature(15, np.stack([(radius + half) * np.cos(th_out), (radius + half) * np.sin(th_out) + radius], 1))
    b.feature(15, np.stack([(radius - half) * np.cos(th_in), (radius - half) * np.sin(th_in) + radius], 1))
    th_lane = np.linspace(-np.pi / 2, 1.5 * np.pi, 61)
    b.feature(2, np.stack([radius * np.cos(th_lane), radius * np.sin(th_lane) + radius], 1))
    for start, v in ((0.0, 12.0), (-2.0, 10.0), (0.6, 14.0)):  # start: arc length (rad * R) from the ring's seam
        angle = -np.pi / 2 + start / radius
        x0, y0 = radius * np.cos(angle), radius * np.sin(angle) + radius
        b.agent(1, *drive(x0, y0, angle + np.pi / 2, v, yaw_rate=v / radius))
    b.agent(1, *drive(0.0, 2 * radius, 0.0, 6.0))  # leaves the ring at its top, tangentially
    scene = b.build(ego=0, predict=[1, 3])
    rolls = noisy(scene, rng, 8, sigma=0.05)
    for r in (1, 4, 6):  # these rollouts drive straight on: off the road within a few seconds
        for a in range(3):
            s = scene.agent_state[a, CURRENT]
            t = np.arange(1, 81) * DT * np.hypot(s[4], s[5])
            rolls["x"][r, a] = s[0] + t * np.cos(s[3])
            rolls["y"][r, a] = s[1] + t * np.sin(s[3])
            rolls["heading"][r, a] = s[3]
    return scene, rolls


def case_red_light(rng: np.random.Generator) -> tuple:
    """A signal whose stop point lies on its lane's last segment, and one whose stop point is at its lane's start."""
    b = SceneBuilder("red_light", origin=(1500.0, -700.0))
    approach = b.feature(2, line(-100, 0, 0, 0, 21))
    b.feature(2, line(0, 0, 30, 0, 7))
    b.feature(2, line(30, 0, 150, 0, 41))  # the longest lane: no padding segment
    b.feature(2, line(-100, 10, 0, 10, 21))  # feeds the controlled lane
    controlled = b.feature(2, line(0, 10, 100, 10, 21))
    b.feature(15, line(-100, -3.073, 150, -3.073, 26))
    b.feature(15, line(150, 12.042, -100, 12.042, 26))
    red = np.full(STEPS, 4)
    red[60:] = 6  # STOP, then GO from step 60
    b.signal(approach, red, (-4.0, 0.0))
    b.signal(controlled, np.full(STEPS, 1), (0.5, 10.0))  # ARROW_STOP throughout
    b.agent(1, *drive(-30.0, 0.0, 0.0, 10.0, accel=-2.5))  # stops 10 m before the stop point in the log
    b.agent(1, *drive(-50.0, 0.05, 0.0, 8.0))  # crosses on green in the log
    b.agent(1, *drive(-15.0, 10.0, 0.0, 10.0))  # runs the red at the controlled lane's start in the log
    b.agent(2, *drive(-7.0, -1.5, 0.0, 1.0))  # a pedestrian walking over the stop line while red
    scene = b.build(ego=0, predict=[1, 2, 3])
    rolls = noisy(scene, rng, 8, sigma=0.02)
    cur = scene.agent_state[0, CURRENT]
    t = np.arange(1, 81) * DT
    for r in (0, 3, 5):  # these rollouts run the red light
        rolls["x"][r, 0] = cur[0] + 9.0 * t
    return scene, rolls


def case_invalid_frames(rng: np.random.Generator) -> tuple:
    b = SceneBuilder("invalid_frames")
    straight_road(b, lanes=2)
    b.agent(1, *drive(0.0, 0.0, 0.0, 10.0))
    gone = np.ones(STEPS, bool)
    gone[51:] = False  # leaves the log at step 51
    b.agent(1, *drive(15.0, 0.0, 0.0, 9.0), valid=gone)
    gaps = np.ones(STEPS, bool)
    gaps[[3, 9, 30, 31, 32, 70]] = False  # history and future gaps
    b.agent(1, *drive(5.0, 3.7, 0.0, 11.0), valid=gaps)
    late = np.zeros(STEPS, bool)
    late[20:] = True  # appears after the current step: not simulated
    b.agent(1, *drive(-5.0, 3.7, 0.0, 13.0), valid=late)
    fresh = np.zeros(STEPS, bool)
    fresh[CURRENT:] = True  # no history at all
    b.agent(3, *drive(30.0, 3.7, 0.0, 4.0), valid=fresh)
    scene = b.build(ego=0, predict=[1, 2, 4])
    return scene, noisy(scene, rng, 6, sigma=0.05)


def _steps(first: int = 0, last: int = STEPS, gap: tuple[int, int] | None = None) -> np.ndarray:
    """Validity [91]: True on [first, last), False on the steps of ``gap`` [start, stop)."""
    ok = np.zeros(STEPS, bool)
    ok[first:last] = True
    if gap:
        ok[gap[0]:gap[1]] = False
    return ok


def _pedestrian_dims(rng: np.random.Generator) -> np.ndarray:
    """Per-step box sizes [91, 3] of a pedestrian: length and width change every step (as WOMD's do)."""
    base = np.array([0.8, 0.8, 1.8])
    return base * (1 + 0.25 * np.sin(np.arange(STEPS)[:, None] * rng.uniform(0.1, 0.4, 3) + rng.uniform(0, 6, 3)))


VALIDITY_KINDS = ("vanishes", "occluded", "no_history", "no_future", "pedestrian_sizes", "late_track")


def case_validity(rng: np.random.Generator, kind: str) -> tuple:
    """One object of a partial-validity ``kind`` right ahead of the SDC and beside an evaluated car.

    vanishes: leaves the log at step 45; occluded: invalid on steps 40-47; no_history: first valid at the
    current step; no_future: invalid after the current step; pedestrian_sizes: a pedestrian whose box
    changes size every step; late_track: first valid at step 30 (not simulated). Its invalid steps keep its
    trajectory, so that counting it while invalid would change the others' distances.
    """
    b = SceneBuilder(f"validity_{kind}")
    straight_road(b, lanes=2)
    b.agent(1, *drive(0.0, 0.0, 0.0, 9.0))  # 0: SDC
    b.agent(1, *drive(2.0, 3.7, 0.0, 9.4))  # 1: evaluated, beside the SDC
    b.agent(1, *drive(-12.0, 0.0, 0.0, 9.0))  # 2: not evaluated, behind
    valid = {"vanishes": _steps(last=45), "occluded": _steps(gap=(40, 48)), "no_history": _steps(first=CURRENT),
             "no_future": _steps(last=CURRENT + 1), "late_track": _steps(first=30)}.get(kind)
    if kind == "pedestrian_sizes":
        b.agent(2, *drive(9.0, -3.5, 0.0, 1.4), dims=_pedestrian_dims(rng))
    else:
        b.agent(1, *drive(8.0, 0.0, 0.0, 8.5), valid=valid, fill=None)  # 3: the object of this kind
    predict = [1, 2] if kind == "late_track" else [1, 3]
    scene = b.build(ego=0, predict=predict)
    return scene, noisy(scene, rng, 8, sigma=0.1, heading_sigma=0.02, speed_jitter=0.3)


def case_partly_valid(rng: np.random.Generator, replay: bool = False) -> tuple:
    """Objects whose validity changes inside the window, pedestrians with per-step sizes, a cyclist, TYPE_OTHER.

    A vehicle vanishes after step 50, one is occluded for 8 steps (40-47), one is first valid at the current
    step, an evaluated one has no valid future, a track appears at step 30 (not simulated), a non-evaluated
    one vanishes after step 60 (the vanishing and occluded ones keep their trajectory while invalid).
    ``replay``: the log's future as the rollouts, invalid steps zero-filled (WOMD stores zeros there and the
    official ``scenario_to_joint_scene`` copies invalid states as they are).
    """
    b = SceneBuilder("partly_valid_replay" if replay else "partly_valid")
    straight_road(b, lanes=2)
    b.feature(18, np.array([[28.0, -5.0], [32.0, -5.0], [32.0, 9.0], [28.0, 9.0]]))
    b.agent(1, *drive(0.0, 0.0, 0.0, 9.0))  # 0: SDC
    b.agent(1, *drive(11.0, 0.0, 0.0, 9.2), valid=_steps(last=51), fill=None)  # 1: vanishes at step 51
    b.agent(1, *drive(4.0, 3.7, 0.0, 10.0, accel=-0.4), valid=_steps(gap=(40, 48)), fill=None)  # 2: occluded
    b.agent(1, *drive(-9.0, 3.7, 0.0, 11.0), valid=_steps(first=CURRENT))  # 3: no history
    b.agent(1, *drive(24.0, 0.0, 0.0, 8.0), valid=_steps(last=CURRENT + 1))  # 4: no valid future
    b.agent(2, *drive(8.0, -3.6, 0.0, 1.3), dims=_pedestrian_dims(rng))  # 5
    b.agent(2, *drive(30.0, -4.0, np.pi / 2, 1.1), dims=_pedestrian_dims(rng), valid=_steps(gap=(3, 6)))  # 6
    b.agent(3, *drive(16.0, 5.2, 0.0, 5.0))  # 7: cyclist
    b.agent(4, *drive(21.0, -2.9, 0.3, 0.0))  # 8: TYPE_OTHER, parked on the edge
    b.agent(1, *drive(-2.0, 3.7, 0.0, 12.0), valid=_steps(first=30))  # 9: appears at step 30
    b.agent(1, *drive(-16.0, 0.0, 0.0, 10.5), valid=_steps(last=61), fill=None)  # 10: not evaluated, leaves
    scene = b.build(ego=0, predict=[1, 2, 3, 4, 5, 7])
    if replay:
        rolls = noisy(scene, rng, 4, sigma=0.0, heading_sigma=0.0)
        idx = np.flatnonzero(scene.agent_valid[:, CURRENT])
        for name, channel in (("x", 0), ("y", 1), ("z", 2), ("heading", 3)):
            future = scene.agent_state[idx, CURRENT + 1:, channel]  # [A, 80]
            ok = scene.agent_valid[idx, CURRENT + 1:]
            rolls[name][:] = np.where(ok, future, 0.0)[None].astype(np.float32)
        return scene, rolls
    return scene, noisy(scene, rng, 8, sigma=0.1, heading_sigma=0.02, speed_jitter=0.3)


def case_mixed_types(rng: np.random.Generator) -> tuple:
    b = SceneBuilder("mixed_types")
    straight_road(b, lanes=2)
    b.feature(18, np.array([[40.0, -2.0], [44.0, -2.0], [44.0, 6.0], [40.0, 6.0]]))
    b.agent(1, *drive(10.0, 0.0, 0.0, 7.0))
    b.agent(2, *drive(42.0, -3.0, np.pi / 2, 1.3))
    b.agent(2, *drive(43.0, 7.0, -np.pi / 2, 1.1))
    b.agent(3, *drive(20.0, 3.2, 0.0, 5.5))
    b.agent(3, *drive(0.0, 3.9, 0.0, 6.0))
    b.agent(1, *drive(30.0, 3.7, np.pi, 8.0))  # oncoming, heading pi: unwrapped heading differences
    scene = b.build(ego=0, predict=[1, 2, 3, 5])
    return scene, noisy(scene, rng, 4, sigma=0.1, heading_sigma=0.03, speed_jitter=0.3)


def case_random(seed: int, rollouts: int) -> tuple:
    from arma.data.synthetic import make_scene

    scene = make_scene(num_agents=7, num_map_features=24, points_per_feature=12, seed=seed,
                       scenario_id=f"random_{seed}")
    rng = np.random.default_rng(seed)
    return scene, noisy(scene, rng, rollouts, sigma=0.3, heading_sigma=0.1, speed_jitter=0.5)


def build_cases() -> dict[str, tuple]:
    rng = np.random.default_rng(2024)
    cases = [case_following(rng), case_following(rng, replay=True), case_collision(rng), case_offroad_ring(rng),
             case_red_light(rng), case_invalid_frames(rng), case_mixed_types(rng), case_partly_valid(rng),
             case_partly_valid(rng, replay=True), *(case_validity(rng, kind) for kind in VALIDITY_KINDS),
             case_random(1, 8), case_random(2, 16)]
    return {scene.scenario_id: (scene, rolls) for scene, rolls in cases}


def save_case(path: Path, scene, rollouts: dict[str, np.ndarray]) -> None:
    arrays = {f"scene/{k}": v for k, v in scene.to_arrays().items()}
    arrays.update({f"rollouts/{k}": v for k, v in rollouts.items()})
    np.savez_compressed(path, **arrays)


def load_case(path: Path) -> tuple:
    """(Scene, rollouts dict) of a fixture written by save_case."""
    from arma.data.scene import Scene

    with np.load(path) as z:
        scene = Scene.from_arrays({k[6:]: z[k] for k in z.files if k.startswith("scene/")})
        rolls = {k[9:]: z[k] for k in z.files if k.startswith("rollouts/")}
    return scene, rolls


def write_official_inputs(folder: Path, name: str, scene, rollouts: dict[str, np.ndarray]) -> None:
    from arma.data.womd.to_proto import scene_to_scenario

    (folder / f"{name}.scenario.pb").write_bytes(scene_to_scenario(scene).SerializeToString())
    np.savez(folder / f"{name}.rollouts.npz", **rollouts)


def arma_main(keep: Path | None) -> None:
    FIXTURES.mkdir(parents=True, exist_ok=True)
    cases = build_cases()
    with tempfile.TemporaryDirectory() as tmp:
        folder = keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for name, (scene, rolls) in cases.items():
            save_case(FIXTURES / f"{name}.npz", scene, rolls)
            write_official_inputs(folder, name, scene, rolls)
        subprocess.run([OFFICIAL_PYTHON, __file__, "--official", str(folder)], check=True)
        subprocess.run([OFFICIAL_PYTHON, __file__, "--geometry", str(FIXTURES / "official_geometry.npz")], check=True)
        results = json.loads((folder / "official.json").read_text())
        shutil.copyfile(folder / "official_features.npz", FIXTURES / "official_features.npz")
    results["source"] = {"package": "waymo-open-dataset-tf-2-12-0==1.6.7", "date": datetime.date.today().isoformat(),
                         "script": "scripts/official_realism_fixtures.py"}
    (FIXTURES / "official.json").write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(cases)} cases and official.json to {FIXTURES}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--official", type=Path, help="(official venv) score the cases of this folder")
    parser.add_argument("--time", type=Path, nargs=2, metavar=("PB", "NPZ"), help="(official venv) time one case")
    parser.add_argument("--geometry", type=Path, help="(official venv) write the feature-level fixture (npz) here")
    parser.add_argument("--keep", type=Path, help="(arma venv) keep the official inputs in this folder")
    args = parser.parse_args()
    if args.official:
        official_main(args.official)
    elif args.time:
        official_time(*args.time)
    elif args.geometry:
        official_geometry(args.geometry)
    else:
        sys.path.insert(0, str(ROOT / "src"))
        arma_main(args.keep)


if __name__ == "__main__":
    main()
