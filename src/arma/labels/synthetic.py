"""A hand-built junction scene with one agent per maneuver and SUMO-style ground truth (test fixture).

Map (right-hand traffic, 3.5 m lanes): an eastbound two-lane road A (A0 right, A1 left, x < 0),
a junction with straight lanes to road B (x > 20), a right-turn lane A0 -> southbound S0, a
left-turn lane A1 -> northbound N1 and a U-turn lane A1 -> westbound W1. Agents (``AGENTS``):
keep lane, left / right lane change (smooth lateral S-curves over frames ``LC_FRAMES``), right
and left turns and a U-turn through the junction lanes, a stop (``STOP_FRAMES``), a pedestrian,
and a vehicle that leaves at frame 50. ``scene.extras`` holds ``sumo_lane_id``,
``sumo_lc_event``, ``sumo_lc_maneuver`` and ``sumo_conn_dir`` as a SUMO scene would.
"""

from __future__ import annotations

import numpy as np

from arma.data.codes import AgentType, MapType
from arma.data.scene import (
    DT,
    HEADING,
    HEIGHT,
    LENGTH,
    NUM_STEPS,
    VX,
    VY,
    WIDTH,
    IdLists,
    Scene,
    X,
    Y,
)

W = 3.5  # lane width
LC_FRAMES = (30, 70)  # lateral S-curve of the lane changes
STOP_FRAMES = (40, 70)  # the stopping agent stands still on these frames
JUNCTION_FRAME = 30  # turning agents enter their junction lane here
AGENTS = ("keep", "left_lc", "right_lc", "right_turn", "left_turn", "u_turn", "stop", "pedestrian", "leaves")
CONN_DIR = {"J_S0": 1, "J_S1": 1, "J_L": 2, "J_R": 3, "J_U": 4}


def line(p0: tuple[float, float], p1: tuple[float, float], step: float = 2.0) -> np.ndarray:
    n = max(int(np.ceil(np.hypot(p1[0] - p0[0], p1[1] - p0[1]) / step)), 1) + 1
    return np.linspace(p0, p1, n)


def arc(center: tuple[float, float], radius: float, a0: float, a1: float, n: int = 24) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=1)


def _lanes() -> dict[str, np.ndarray]:
    r_right, r_left, r_u = 10.0, 16.5, 3.0
    return {
        "A0": line((-300.0, 0.0), (0.0, 0.0)),
        "A1": line((-300.0, W), (0.0, W)),
        "J_S0": line((0.0, 0.0), (20.0, 0.0)),
        "J_S1": line((0.0, W), (20.0, W)),
        "B0": line((20.0, 0.0), (300.0, 0.0)),
        "B1": line((20.0, W), (300.0, W)),
        "J_R": arc((0.0, -r_right), r_right, np.pi / 2, 0.0),
        "S0": line((r_right, -r_right), (r_right, -300.0)),
        "J_L": arc((0.0, W + r_left), r_left, -np.pi / 2, 0.0),
        "N1": line((r_left, W + r_left), (r_left, 300.0)),
        "J_U": arc((0.0, W + r_u), r_u, -np.pi / 2, np.pi / 2),
        "W1": line((0.0, W + 2 * r_u), (-300.0, W + 2 * r_u)),
    }


_EXITS = {"A0": ["J_S0", "J_R"], "A1": ["J_S1", "J_L", "J_U"], "J_S0": ["B0"], "J_S1": ["B1"], "J_R": ["S0"],
          "J_L": ["N1"], "J_U": ["W1"]}
_LEFT = {"A0": ["A1"], "B0": ["B1"]}
_ROUTES = {"right_turn": ("A0", "J_R", "S0"), "left_turn": ("A1", "J_L", "N1"), "u_turn": ("A1", "J_U", "W1")}
_SPEED = {"right_turn": 8.0, "left_turn": 8.0, "u_turn": 4.0}


def along(polylines: list[np.ndarray], s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions [T, 2], headings [T] and piece index [T] at arc lengths ``s`` [T] along joined pieces."""
    pts = np.concatenate([p if i == 0 else p[1:] for i, p in enumerate(polylines)])
    piece = np.concatenate([np.full(len(p) - (i > 0), i) for i, p in enumerate(polylines)])
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    xy = np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1)
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(pts) - 2)
    d = pts[seg + 1] - pts[seg]
    return xy, np.arctan2(d[:, 1], d[:, 0]), piece[seg + 1]


def _smooth_step(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    tau = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * tau))


def maneuver_scene() -> Scene:
    """The junction scene with one agent per maneuver (see module docstring)."""
    lanes = _lanes()
    names = list(lanes)
    lane_id = {name: 1000 + i for i, name in enumerate(names)}
    t = np.arange(NUM_STEPS) * DT
    n = len(AGENTS)
    xy = np.zeros((n, NUM_STEPS, 2))
    heading = np.zeros((n, NUM_STEPS))
    speed = np.zeros((n, NUM_STEPS))
    on_lane = np.full((n, NUM_STEPS), -1, np.int64)
    lc_event = np.zeros((n, NUM_STEPS), np.int8)
    lc_maneuver = np.zeros((n, NUM_STEPS), np.int8)
    conn_dir = np.zeros((n, NUM_STEPS), np.int8)

    def straight(i: int, x0: float, y0: float, v: np.ndarray, lane: str) -> None:
        xy[i, :, 0] = x0 + np.concatenate([[0.0], np.cumsum(v[:-1] * DT)])
        xy[i, :, 1] = y0
        speed[i] = v
        on_lane[i] = lane_id[lane]

    straight(0, -150.0, 0.0, np.full(NUM_STEPS, 10.0), "A0")
    for i, (src, dst, sign) in ((1, ("A0", "A1", 1)), (2, ("A1", "A0", -1))):
        v = 12.0
        y0 = 0.0 if src == "A0" else W
        t0, t1 = LC_FRAMES[0] * DT, LC_FRAMES[1] * DT
        lateral = sign * W * _smooth_step(t, t0, t1)
        lat_speed = sign * W * np.pi / (2 * (t1 - t0)) * np.sin(np.pi * np.clip((t - t0) / (t1 - t0), 0, 1))
        xy[i, :, 0] = -250.0 + v * t
        xy[i, :, 1] = y0 + lateral
        heading[i] = np.arctan2(lat_speed, v)
        speed[i] = np.hypot(v, lat_speed)
        cross = int(np.argmax(np.abs(lateral) >= W / 2))
        on_lane[i] = np.where(np.arange(NUM_STEPS) < cross, lane_id[src], lane_id[dst])
        lc_event[i, cross] = sign
        lc_maneuver[i, LC_FRAMES[0]:LC_FRAMES[1] + 1] = sign
    for i, name in ((3, "right_turn"), (4, "left_turn"), (5, "u_turn")):
        route = _ROUTES[name]
        v = _SPEED[name]
        s = 300.0 - v * JUNCTION_FRAME * DT + v * t
        xy[i], heading[i], piece = along([lanes[r] for r in route], s)
        speed[i] = v
        on_lane[i] = np.asarray([lane_id[r] for r in route])[piece]
        conn_dir[i] = np.where(piece == 1, CONN_DIR[route[1]], 0)
    stop_v = np.interp(t, [0.0, 2.0, STOP_FRAMES[0] * DT, STOP_FRAMES[1] * DT, 8.0, 9.0],
                       [10.0, 10.0, 0.0, 0.0, 8.0, 8.0])
    straight(6, 30.0, 0.0, stop_v, "B0")
    straight(7, -100.0, -6.0, np.full(NUM_STEPS, 1.4), "A0")
    on_lane[7] = -1
    straight(8, -200.0, W, np.full(NUM_STEPS, 15.0), "A1")

    state = np.zeros((n, NUM_STEPS, 9), np.float32)
    state[..., X], state[..., Y] = xy[..., 0], xy[..., 1]
    state[..., HEADING] = heading
    state[..., VX], state[..., VY] = speed * np.cos(heading), speed * np.sin(heading)
    state[..., LENGTH], state[..., WIDTH], state[..., HEIGHT] = 4.5, 1.9, 1.6
    valid = np.ones((n, NUM_STEPS), bool)
    valid[8, 51:] = False
    state[~valid] = 0.0
    on_lane[~valid] = -1
    agent_type = np.full(n, AgentType.VEHICLE, np.int8)
    agent_type[7] = AgentType.PEDESTRIAN

    points = [np.concatenate([lanes[k], np.zeros((len(lanes[k]), 1))], axis=1) for k in names]
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in points])]).astype(np.int64)
    entries = {k: [a for a, outs in _EXITS.items() if k in outs] for k in names}
    rights = {k: [a for a, ls in _LEFT.items() if k in ls] for k in names}

    def ids(table: dict[str, list[str]]) -> IdLists:
        return IdLists.from_lists([[lane_id[x] for x in table.get(k, [])] for k in names])

    k = len(names)
    return Scene(
        scenario_id="labels-maneuvers",
        timestamps=t.astype(np.float64),
        current_index=10,
        agent_id=np.arange(n, dtype=np.int64) + 1,
        agent_type=agent_type,
        agent_state=state,
        agent_valid=valid,
        ego_index=0,
        predict_index=np.arange(n, dtype=np.int64),
        interest_index=np.zeros(0, np.int64),
        map_points=np.concatenate(points).astype(np.float32),
        map_offsets=offsets,
        map_id=np.asarray([lane_id[x] for x in names], np.int64),
        map_type=np.full(k, MapType.LANE_SURFACE_STREET, np.int16),
        map_speed_limit=np.full(k, 13.9, np.float32),
        map_entry=ids(entries),
        map_exit=ids(_EXITS),
        map_left=ids(_LEFT),
        map_right=ids(rights),
        map_stop_lanes=IdLists.empty(k),
        signal_lane_id=np.zeros(0, np.int64),
        signal_state=np.zeros((NUM_STEPS, 0), np.int8),
        signal_stop_point=np.zeros((0, 3), np.float32),
        extras={"sumo_lane_id": on_lane, "sumo_lc_event": lc_event, "sumo_lc_maneuver": lc_maneuver,
                "sumo_conn_dir": conn_dir},
    )


def track_scene(lanes: dict[str, np.ndarray], xy: np.ndarray, heading: np.ndarray | None = None,
                exits: dict[str, list[str]] | None = None, lefts: dict[str, list[str]] | None = None,
                valid: np.ndarray | None = None) -> Scene:
    """A one-vehicle scene on hand-made lanes (test fixture).

    ``lanes``: name -> centreline [n, 2]; ``xy`` [T, 2] the vehicle's box centre per frame (T = len(xy), 0.1 s
    apart); ``heading`` [T] defaults to the direction of motion; ``exits`` / ``lefts``: lane graph by name.
    """
    t = xy.shape[0]
    d = np.gradient(xy, DT, axis=0)  # [T, 2]
    if heading is None:
        heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    speed = np.hypot(d[:, 0], d[:, 1])
    names = list(lanes)
    lane_id = {name: 2000 + i for i, name in enumerate(names)}
    exits, lefts = exits or {}, lefts or {}
    entries = {k: [a for a, outs in exits.items() if k in outs] for k in names}
    rights = {k: [a for a, ls in lefts.items() if k in ls] for k in names}

    def ids(table: dict[str, list[str]]) -> IdLists:
        return IdLists.from_lists([[lane_id[x] for x in table.get(k, [])] for k in names])

    state = np.zeros((1, t, 9), np.float32)
    state[0, :, X], state[0, :, Y], state[0, :, HEADING] = xy[:, 0], xy[:, 1], heading
    state[0, :, VX], state[0, :, VY] = speed * np.cos(heading), speed * np.sin(heading)
    state[0, :, LENGTH], state[0, :, WIDTH], state[0, :, HEIGHT] = 4.5, 1.9, 1.6
    points = [np.concatenate([lanes[k], np.zeros((len(lanes[k]), 1))], axis=1) for k in names]
    k = len(names)
    return Scene(
        scenario_id="labels-track", timestamps=np.arange(t) * DT, current_index=min(10, t - 1),
        agent_id=np.ones(1, np.int64), agent_type=np.full(1, AgentType.VEHICLE, np.int8), agent_state=state,
        agent_valid=np.ones((1, t), bool) if valid is None else valid.reshape(1, t), ego_index=0,
        predict_index=np.zeros(1, np.int64), interest_index=np.zeros(0, np.int64),
        map_points=(np.concatenate(points) if points else np.zeros((0, 3))).astype(np.float32),
        map_offsets=np.concatenate([[0], np.cumsum([len(p) for p in points])]).astype(np.int64),
        map_id=np.asarray([lane_id[x] for x in names], np.int64),
        map_type=np.full(k, MapType.LANE_SURFACE_STREET, np.int16), map_speed_limit=np.full(k, 13.9, np.float32),
        map_entry=ids(entries), map_exit=ids(exits), map_left=ids(lefts), map_right=ids(rights),
        map_stop_lanes=IdLists.empty(k), signal_lane_id=np.zeros(0, np.int64),
        signal_state=np.zeros((t, 0), np.int8), signal_stop_point=np.zeros((0, 3), np.float32), extras={},
    )
