"""SUMO network → Waymo-style map features (whole network, built once per simulation).

Lanes: every drivable lane, junction lanes included, resampled along their
centerline, with entry / exit lanes from the connections and same-direction
neighbours from lane indices of one edge. Road edges: the right boundary of
each edge's rightmost drivable lane, the left boundary of one-way edges
(reversed), and the curb around junction corners (the outer boundary of the
sharpest right turn of each approach, its chain of junction lanes as one
curb); the road lies to the left of every edge, as in WOMD.
Road lines: broken white between same-direction lanes, double yellow between
directions. Crosswalks from SUMO crossings. Stop signs at all-way-stop
junctions. Signals: one per signalled connection, on its first junction lane,
with the stop point at that lane's start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arma.data.codes import MapType, SignalState
from arma.data.scene import IdLists
from arma.data.sumo.network import Lane, SumoNet

# The map builder's version, kept with every scene shard: a shard of another version is regenerated, and release
# checkpoints record it. 2: a junction curb follows the whole turn (version 1 cut it where SUMO splits the turn at
# an internal junction, leaving a gap of a few metres at most junction corners, which read as off-road). 3: one
# curb per approach lane, its sharpest right turn (a slighter right turn at a skewed junction drew a curb across
# the junction).
MAP_VERSION = 3

# Direction codes of junction connections (ground truth ``sumo_conn_dir``).
CONN_DIR_CODES = {"s": 1, "l": 2, "r": 3, "t": 4, "L": 5, "R": 6}
_LEFTISH = frozenset({"l", "L", "t"})


@dataclass
class NetMap:
    """Map features of a whole network plus the lookups the scene builder needs."""

    points: np.ndarray  # float32 [P, 3]
    offsets: np.ndarray  # int64 [K+1]
    ids: np.ndarray  # int64 [K]
    types: np.ndarray  # int16 [K]
    speed_limit: np.ndarray  # float32 [K]
    entry: IdLists
    exit: IdLists
    left: IdLists
    right: IdLists
    stop_lanes: IdLists
    lane_map_id: dict[str, int]  # SUMO lane id -> map id (drivable lanes only)
    lane_conn_dir: dict[str, int]  # junction lane id -> CONN_DIR_CODES value
    signal_lane: np.ndarray  # int64 [S], map ids
    signal_stop_point: np.ndarray  # float32 [S, 3]
    signal_tls: list[str]  # [S]
    signal_link: np.ndarray  # int64 [S]
    signal_leftish: np.ndarray  # bool [S]: left / U-turn connection (arrow states)
    lane_signals: dict[str, list[int]]  # normal SUMO lane id -> its signal indices


def resample(shape: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` m along a polyline, both ends kept. ``shape``: [n, 2] → [m, 2]."""
    if shape.shape[0] < 2:
        return shape
    seg = np.linalg.norm(np.diff(shape, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return shape[:1]
    n = max(int(np.ceil(s[-1] / spacing)), 1) + 1
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, shape[:, 0]), np.interp(u, s, shape[:, 1])], axis=1)


def offset_polyline(shape: np.ndarray, distance: float) -> np.ndarray:
    """Shift a polyline sideways (positive = left of its direction). ``shape``: [n, 2]."""
    d = np.diff(shape, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    tangent = np.concatenate([d[:1], d[:-1] + d[1:], d[-1:]], axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return shape + distance * normal


def signal_state_code(char: str, leftish: bool) -> int:
    """SUMO link state character → WOMD lane state (arrows for left / U-turn links)."""
    if char in "Gg":
        return SignalState.ARROW_GO if (leftish and char == "G") else SignalState.GO
    if char in "yu":
        return SignalState.ARROW_CAUTION if leftish else SignalState.CAUTION
    if char == "r":
        return SignalState.ARROW_STOP if leftish else SignalState.STOP
    if char == "s":
        return SignalState.FLASHING_STOP
    if char == "o":
        return SignalState.FLASHING_CAUTION
    return SignalState.UNKNOWN


class _Builder:
    def __init__(self, spacing: float):
        self.spacing = spacing
        self.polylines: list[np.ndarray] = []
        self.types: list[int] = []
        self.speeds: list[float] = []
        self.stop_lanes: list[list[int]] = []

    def add(self, pts: np.ndarray, kind: int, speed: float = 0.0, stop_lanes: list[int] | None = None) -> int:
        self.polylines.append(pts)
        self.types.append(int(kind))
        self.speeds.append(speed)
        self.stop_lanes.append(stop_lanes or [])
        return len(self.polylines) - 1


def _lane_kind(lane: Lane) -> MapType:
    return MapType.LANE_SURFACE_STREET if lane.allows("passenger") else MapType.LANE_BIKE_LANE


def build_net_map(net: SumoNet, spacing: float) -> NetMap:
    """Map features of the whole network (see module docstring)."""
    b = _Builder(spacing)
    lanes = [ln for ln in net.lanes.values() if ln.drivable and net.edges[ln.edge].function in ("", "internal")]
    lanes.sort(key=lambda ln: ln.id)
    lane_map_id: dict[str, int] = {}
    for ln in lanes:
        lane_map_id[ln.id] = b.add(resample(ln.shape, spacing), _lane_kind(ln), ln.speed)

    entry = [[] for _ in lanes]
    exit_ = [[] for _ in lanes]
    for c in net.connections:
        first = c.via or c.to_lane
        if c.from_lane in lane_map_id and first in lane_map_id:
            exit_[lane_map_id[c.from_lane]].append(lane_map_id[first])
            entry[lane_map_id[first]].append(lane_map_id[c.from_lane])
    left, right = _neighbours(net, lane_map_id, len(lanes))
    lane_conn_dir = _junction_directions(net, lane_map_id)
    _add_edge_boundaries(net, b)
    _add_junction_curbs(net, b)
    for edge in net.edges.values():
        if edge.function == "crossing":
            for ln in edge.lanes:
                b.add(_crossing_polygon(ln), MapType.CROSSWALK)
    for j in net.junctions.values():
        if j.type == "allway_stop":
            for lane_id in j.inc_lanes:
                if lane_id in lane_map_id:
                    b.add(net.lanes[lane_id].shape[-1:], MapType.STOP_SIGN, stop_lanes=[lane_map_id[lane_id]])

    k = len(b.polylines)
    pad = [[] for _ in range(k - len(lanes))]
    pts2d = np.concatenate(b.polylines)
    signals = _signals(net, lane_map_id)
    return NetMap(
        points=np.concatenate([pts2d, np.zeros((pts2d.shape[0], 1))], axis=1).astype(np.float32),
        offsets=np.concatenate([[0], np.cumsum([p.shape[0] for p in b.polylines])]).astype(np.int64),
        ids=np.arange(k, dtype=np.int64),
        types=np.asarray(b.types, np.int16),
        speed_limit=np.asarray(b.speeds, np.float32),
        entry=IdLists.from_lists([sorted(set(x)) for x in entry] + pad),
        exit=IdLists.from_lists([sorted(set(x)) for x in exit_] + pad),
        left=IdLists.from_lists(left + pad),
        right=IdLists.from_lists(right + pad),
        stop_lanes=IdLists.from_lists(b.stop_lanes),
        lane_map_id=lane_map_id,
        lane_conn_dir=lane_conn_dir,
        **signals,
    )


def _neighbours(net: SumoNet, lane_map_id: dict[str, int], n: int) -> tuple[list[list[int]], list[list[int]]]:
    left: list[list[int]] = [[] for _ in range(n)]
    right: list[list[int]] = [[] for _ in range(n)]
    for edge in net.edges.values():
        drivable = sorted((ln for ln in edge.lanes if ln.id in lane_map_id), key=lambda ln: ln.index)
        for lo, hi in zip(drivable[:-1], drivable[1:], strict=True):
            left[lane_map_id[lo.id]].append(lane_map_id[hi.id])
            right[lane_map_id[hi.id]].append(lane_map_id[lo.id])
    return left, right


def _junction_directions(net: SumoNet, lane_map_id: dict[str, int]) -> dict[str, int]:
    """Direction code of every junction lane: its connection's, along the connection's chain of junction lanes."""
    out: dict[str, int] = {}
    for c in net.connections:
        if c.via and not net.lanes[c.from_lane].internal and c.direction in CONN_DIR_CODES and c.via in net.lanes:
            for lane in internal_chain(net, c.via):
                out.setdefault(lane.id, CONN_DIR_CODES[c.direction])
    return {k: v for k, v in out.items() if k in lane_map_id}


def _add_edge_boundaries(net: SumoNet, b: _Builder) -> None:
    for edge in net.normal_edges():
        drivable = sorted((ln for ln in edge.lanes if ln.drivable), key=lambda ln: ln.index)
        if not drivable:
            continue
        rightmost, leftmost = drivable[0], drivable[-1]
        b.add(resample(offset_polyline(rightmost.shape, -rightmost.width / 2), b.spacing),
              MapType.ROAD_EDGE_BOUNDARY)
        for lo in drivable[:-1]:
            b.add(resample(offset_polyline(lo.shape, lo.width / 2), b.spacing),
                  MapType.ROAD_LINE_BROKEN_SINGLE_WHITE)
        boundary = resample(offset_polyline(leftmost.shape, leftmost.width / 2), b.spacing)
        reverse = net.reverse_edge(edge)
        if reverse is None:
            b.add(boundary[::-1].copy(), MapType.ROAD_EDGE_BOUNDARY)
        elif edge.id < reverse.id:
            b.add(boundary, MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW)


def internal_chain(net: SumoNet, via: str) -> list[Lane]:
    """The junction lanes a connection drives through: its ``via`` lane, then the via lanes of the internal
    connections after it (SUMO splits a turn at an internal junction, e.g. where it waits before a crossing)."""
    after = net.internal_next
    chain = [net.lanes[via]]
    while chain[-1].id in after and after[chain[-1].id] in net.lanes and len(chain) <= len(after):
        chain.append(net.lanes[after[chain[-1].id]])
    return chain


def _joined(chain: list[Lane]) -> np.ndarray:
    """The centerlines of consecutive lanes as one polyline (a point shared by two lanes once). -> [n, 2]."""
    parts = [chain[0].shape]
    for prev, lane in zip(chain[:-1], chain[1:], strict=True):
        parts.append(lane.shape[1:] if np.allclose(lane.shape[0], prev.shape[-1]) else lane.shape)
    return np.concatenate(parts)


def turn_angle(chain: list[Lane]) -> float:
    """Signed heading change (rad, left positive) from the start of a chain of lanes to its end."""
    first, last = chain[0].shape, chain[-1].shape
    a, b = first[1] - first[0], last[-1] - last[-2]
    return float(np.arctan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1]))


def _add_junction_curbs(net: SumoNet, b: _Builder) -> None:
    """The curb from each approach's rightmost drivable lane to the road on its right: the outer boundary of its
    sharpest right turn (every junction lane of the turn as one curb). A slighter right turn from the same lane
    (to a road further round, at a skewed junction) crosses the junction: it draws none."""
    rightmost = {}
    for edge in net.normal_edges():
        drivable = sorted((ln for ln in edge.lanes if ln.drivable), key=lambda ln: ln.index)
        if drivable:
            rightmost[drivable[0].id] = drivable[0]
    sharpest: dict[str, tuple[float, list[Lane]]] = {}
    for c in net.connections:
        if c.from_lane in rightmost and c.via and c.direction in ("r", "R") and c.via in net.lanes:
            chain = internal_chain(net, c.via)
            angle = turn_angle(chain)
            if c.from_lane not in sharpest or angle < sharpest[c.from_lane][0]:
                sharpest[c.from_lane] = (angle, chain)
    for lane_id in sorted(sharpest):
        chain = sharpest[lane_id][1]
        b.add(resample(offset_polyline(_joined(chain), -chain[0].width / 2), b.spacing), MapType.ROAD_EDGE_BOUNDARY)


def _crossing_polygon(lane: Lane) -> np.ndarray:
    """Rectangle around a crossing's centerline, [4, 2]."""
    ends = lane.shape[[0, -1]]
    left, right = offset_polyline(ends, lane.width / 2), offset_polyline(ends, -lane.width / 2)
    return np.stack([right[0], right[1], left[1], left[0]])


def _signals(net: SumoNet, lane_map_id: dict[str, int]) -> dict[str, object]:
    rows = [c for c in net.connections if c.tls and c.via in lane_map_id and c.link_index >= 0
            and c.from_lane in lane_map_id]
    lane_signals: dict[str, list[int]] = {}
    for i, c in enumerate(rows):
        lane_signals.setdefault(c.from_lane, []).append(i)
    stop = np.array([[*net.lanes[c.via].shape[0], 0.0] for c in rows], np.float32).reshape(-1, 3)
    return {
        "signal_lane": np.array([lane_map_id[c.via] for c in rows], np.int64),
        "signal_stop_point": stop,
        "signal_tls": [c.tls for c in rows],
        "signal_link": np.array([c.link_index for c in rows], np.int64),
        "signal_leftish": np.array([c.direction in _LEFTISH for c in rows], bool),
        "lane_signals": lane_signals,
    }
