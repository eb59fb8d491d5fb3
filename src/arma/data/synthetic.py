"""Synthetic, schema-valid scenes of any size (fixtures for tests and benchmarks).

The geometry is simple (straight parallel lanes, agents driving along them) but
every field is populated: all map feature kinds, lane topology, stop signs,
per-frame signals, partial validity.
"""

from __future__ import annotations

import numpy as np

from arma.data.codes import AgentType, MapType, SignalState
from arma.data.scene import CURRENT_INDEX, DT, HEADING, HEIGHT, LENGTH, NUM_STEPS, VX, VY, WIDTH, IdLists, Scene, X, Y

_FEATURE_CYCLE = (
    MapType.LANE_SURFACE_STREET, MapType.LANE_SURFACE_STREET, MapType.LANE_FREEWAY, MapType.LANE_BIKE_LANE,
    MapType.ROAD_LINE_BROKEN_SINGLE_WHITE, MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW, MapType.ROAD_EDGE_BOUNDARY,
    MapType.ROAD_EDGE_MEDIAN, MapType.CROSSWALK, MapType.SPEED_BUMP, MapType.DRIVEWAY, MapType.STOP_SIGN,
)


def make_scene(num_agents: int = 8, num_map_features: int = 24, points_per_feature: int = 20,
               num_steps: int = NUM_STEPS, seed: int = 0, scenario_id: str | None = None) -> Scene:
    """A valid scene with ``num_agents`` agents and ``num_map_features`` features of every kind."""
    rng = np.random.default_rng(seed)
    t = np.arange(num_steps) * DT
    kinds = [_FEATURE_CYCLE[k % len(_FEATURE_CYCLE)] for k in range(num_map_features)]
    points, offsets, lane_rows = [], [0], []
    for k, kind in enumerate(kinds):
        n = 1 if kind == MapType.STOP_SIGN else (4 if kind in (MapType.CROSSWALK, MapType.SPEED_BUMP,
                                                               MapType.DRIVEWAY) else points_per_feature)
        xs = np.linspace(0.0, 100.0, n) if n > 1 else np.zeros(1)
        pts = np.stack([xs, np.full(n, 3.5 * k), np.zeros(n)], axis=1)
        points.append(pts)
        offsets.append(offsets[-1] + n)
        if kind in (MapType.LANE_SURFACE_STREET, MapType.LANE_FREEWAY, MapType.LANE_BIKE_LANE):
            lane_rows.append(k)
    map_id = (np.arange(num_map_features) + 100).astype(np.int64)
    lane_ids = map_id[lane_rows]
    entry, exit_, left, right, stop = ([[] for _ in kinds] for _ in range(5))
    for j, k in enumerate(lane_rows):
        if j > 0:
            entry[k].append(int(lane_ids[j - 1]))
            right[k].append(int(lane_ids[j - 1]))
        if j + 1 < len(lane_rows):
            exit_[k].append(int(lane_ids[j + 1]))
            left[k].append(int(lane_ids[j + 1]))
    for k, kind in enumerate(kinds):
        if kind == MapType.STOP_SIGN and lane_ids.size:
            stop[k].append(int(lane_ids[0]))
    speed = np.where([kk in (MapType.LANE_SURFACE_STREET, MapType.LANE_FREEWAY) for kk in kinds], 13.4, 0.0)

    state = np.zeros((num_agents, num_steps, 9), np.float32)
    lane_y = 3.5 * np.array(lane_rows if lane_rows else [0])
    speeds = rng.uniform(0.0, 15.0, num_agents)
    heading = rng.choice([0.0, np.pi - 1e-3], num_agents)
    for i in range(num_agents):
        direction = np.cos(heading[i])
        state[i, :, X] = rng.uniform(0, 50) + direction * speeds[i] * t
        state[i, :, Y] = lane_y[i % lane_y.size] + rng.normal(0, 0.1)
        state[i, :, HEADING] = heading[i]
        state[i, :, VX] = speeds[i] * np.cos(heading[i])
        state[i, :, VY] = speeds[i] * np.sin(heading[i])
        state[i, :, LENGTH], state[i, :, WIDTH], state[i, :, HEIGHT] = 4.5, 1.9, 1.6
    valid = np.ones((num_agents, num_steps), bool)
    for i in range(1, num_agents, 3):  # some agents leave early
        valid[i, rng.integers(CURRENT_INDEX + 1, num_steps):] = False
    state[~valid] = 0.0
    agent_type = np.full(num_agents, AgentType.VEHICLE, np.int8)
    agent_type[2::5] = AgentType.PEDESTRIAN
    agent_type[4::7] = AgentType.CYCLIST

    n_sig = min(len(lane_rows), 4)
    signal_state = np.full((num_steps, n_sig), SignalState.GO, np.int8)
    signal_state[num_steps // 2:, ::2] = SignalState.STOP
    stop_points = np.stack([points[lane_rows[j]][-1] for j in range(n_sig)]) if n_sig else np.zeros((0, 3))
    return Scene(
        scenario_id=scenario_id or f"synthetic-{seed}",
        timestamps=t.astype(np.float64),
        current_index=min(CURRENT_INDEX, num_steps - 1),
        agent_id=(np.arange(num_agents) * 7 + 1).astype(np.int64),
        agent_type=agent_type,
        agent_state=state,
        agent_valid=valid,
        ego_index=0,
        predict_index=np.arange(min(num_agents, 4), dtype=np.int64)[valid[:min(num_agents, 4), CURRENT_INDEX]],
        interest_index=np.arange(min(num_agents, 2), dtype=np.int64),
        map_points=np.concatenate(points).astype(np.float32),
        map_offsets=np.asarray(offsets, np.int64),
        map_id=map_id,
        map_type=np.asarray(kinds, np.int16),
        map_speed_limit=speed.astype(np.float32),
        map_entry=IdLists.from_lists(entry),
        map_exit=IdLists.from_lists(exit_),
        map_left=IdLists.from_lists(left),
        map_right=IdLists.from_lists(right),
        map_stop_lanes=IdLists.from_lists(stop),
        signal_lane_id=lane_ids[:n_sig].astype(np.int64),
        signal_state=signal_state,
        signal_stop_point=stop_points.astype(np.float32),
    )
