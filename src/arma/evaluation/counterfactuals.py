"""Counterfactual targets of a decision-list scene: benchmark maneuvers the log does *not* perform that the map
allows from the ego's lane at the current frame, found from the lane graph and the centerlines alone.

- lane change left / right: the ego's lane has a same-direction neighbour on that side and at least
  ``min_lane_change_m`` of it lies ahead of the ego;
- turn left / right: a lane turning that way (net heading change between ``turn_deg`` and ``u_turn_deg``) starts
  within reach along the exits of the ego's lane (reach: the distance at the current speed over the horizon, at
  least ``min_reach_m``);
- keep lane (where the log changes lane or turns): a chain of straight lanes (net heading change at most
  ``straight_deg``) continues the ego's lane along its exits over the reach, or to the edge of the mapped lanes.
Every class the map does not allow is returned as refused, with the reason, so the list counts it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from arma.data.scene import VX, VY, Scene, X, Y
from arma.labels.meta_action import META_ACTION_NAMES, MetaAction
from arma.metrics.decision import DECISION_CLASSES


@dataclass(frozen=True)
class CounterfactualRule:
    """Bounds of the map search (``eval.counterfactual`` of ``eval=decision_list``)."""

    min_lane_change_m: float = 30.0
    turn_deg: float = 45.0
    u_turn_deg: float = 135.0
    straight_deg: float = 20.0
    horizon_s: float = 8.0
    min_reach_m: float = 20.0


@dataclass(frozen=True)
class Counterfactual:
    target: int  # MetaAction code
    how: str  # what in the map allows it


def lane_points(scene: Scene, row: int) -> np.ndarray:
    """Centerline points [P, 2] of map feature ``row``."""
    return scene.map_points[scene.map_offsets[row]:scene.map_offsets[row + 1], :2].astype(np.float64)


def lane_turn_deg(points: np.ndarray) -> float:
    """Net heading change (deg, left positive) from a polyline's first segment to its last; 0 for < 2 segments."""
    d = np.diff(points, axis=0)
    d = d[np.hypot(d[:, 0], d[:, 1]) > 1e-6]
    if d.shape[0] < 2:
        return 0.0
    first, last = np.arctan2(d[0, 1], d[0, 0]), np.arctan2(d[-1, 1], d[-1, 0])
    return float(np.degrees((last - first + np.pi) % (2 * np.pi) - np.pi))


def length_ahead(points: np.ndarray, xy: np.ndarray) -> float:
    """Arc length of a polyline [P, 2] beyond the projection of ``xy`` [2] onto it."""
    seg = np.diff(points, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    if seg_len.size == 0 or seg_len.sum() <= 0:
        return 0.0
    frac = np.clip(((xy - points[:-1]) * seg).sum(1) / np.maximum(seg_len ** 2, 1e-12), 0.0, 1.0)
    dist = np.hypot(*(points[:-1] + frac[:, None] * seg - xy).T)
    k = int(dist.argmin())
    return float(seg_len[k] * (1 - frac[k]) + seg_len[k + 1:].sum())


def lane_length(points: np.ndarray) -> float:
    """Arc length of a polyline [P, 2]."""
    return float(np.hypot(*np.diff(points, axis=0).T).sum())


def _rows_of(scene: Scene) -> dict[int, int]:
    return {int(i): k for k, i in enumerate(scene.map_id)}


def _exits(scene: Scene, rows: dict[int, int], row: int) -> list[int]:
    return [rows[int(i)] for i in scene.map_exit[row] if int(i) in rows]


def reachable_lanes(scene: Scene, start: int, ahead: float, reach: float) -> list[tuple[int, float]]:
    """(lane row, distance to its start) of every lane reachable along exits from ``start`` whose start lies within
    ``reach`` m; ``ahead``: the ego's distance to the end of ``start``. Breadth-first, each lane once."""
    rows = _rows_of(scene)
    seen, out = {start}, []
    queue = deque((nxt, ahead) for nxt in _exits(scene, rows, start))
    while queue:
        row, dist = queue.popleft()
        if row in seen or dist > reach:
            continue
        seen.add(row)
        out.append((row, dist))
        end = dist + lane_length(lane_points(scene, row))
        queue.extend((nxt, end) for nxt in _exits(scene, rows, row))
    return out


def straight_continues(scene: Scene, start: int, ahead: float, reach: float, straight_deg: float) -> bool:
    """Whether a chain of straight lanes continues ``start`` along its exits over ``reach`` m (or to a lane with no
    exits: the edge of the mapped lanes)."""
    rows = _rows_of(scene)
    stack, seen = [(start, ahead)], {start}
    while stack:
        row, dist = stack.pop()
        exits = _exits(scene, rows, row)
        if dist >= reach or not exits:
            return True
        for nxt in exits:
            points = lane_points(scene, nxt)
            if nxt not in seen and abs(lane_turn_deg(points)) <= straight_deg:
                seen.add(nxt)
                stack.append((nxt, dist + lane_length(points)))
    return False


def counterfactual_targets(scene: Scene, logged: int, lane_row: int, rule: CounterfactualRule
                           ) -> tuple[list[Counterfactual], list[tuple[int, str]]]:
    """The counterfactual targets of ``scene`` (every benchmark class but the ``logged`` target) the map allows
    from the ego's lane (map feature ``lane_row``), and the (class, reason) of those it refuses."""
    ego, t = scene.ego_index, scene.current_index
    xy = scene.agent_state[ego, t, [X, Y]].astype(np.float64)
    speed = float(np.hypot(*scene.agent_state[ego, t, [VX, VY]]))
    reach = max(speed * rule.horizon_s, rule.min_reach_m)
    lane_id = int(scene.map_id[lane_row])
    ahead = length_ahead(lane_points(scene, lane_row), xy)
    found: list[Counterfactual] = []
    refused: list[tuple[int, str]] = []
    turns: dict[int, tuple[int, float, float]] = {}
    for row, dist in reachable_lanes(scene, lane_row, ahead, reach):
        turn = lane_turn_deg(lane_points(scene, row))
        side = MetaAction.TURN_LEFT if turn > 0 else MetaAction.TURN_RIGHT
        if rule.turn_deg <= abs(turn) < rule.u_turn_deg and int(side) not in turns:
            turns[int(side)] = (int(scene.map_id[row]), dist, turn)
    for target in (int(c) for c in DECISION_CLASSES):
        if target == logged:
            continue
        if target in (MetaAction.LEFT_LANE_CHANGE, MetaAction.RIGHT_LANE_CHANGE):
            side = "left" if target == MetaAction.LEFT_LANE_CHANGE else "right"
            neighbours = (scene.map_left if side == "left" else scene.map_right)[lane_row]
            if neighbours.size and ahead >= rule.min_lane_change_m:
                found.append(Counterfactual(target, f"lane {lane_id} has {side} neighbour {int(neighbours[0])}, "
                                                    f"{ahead:.0f} m ahead"))
            else:
                refused.append((target, f"no {side} neighbour" if not neighbours.size else "lane ends too soon"))
        elif target in (MetaAction.TURN_LEFT, MetaAction.TURN_RIGHT):
            if target in turns:
                lane, dist, turn = turns[target]
                found.append(Counterfactual(target, f"lane {lane} turns {turn:+.0f} deg, {dist:.0f} m ahead along "
                                                    f"the exits of lane {lane_id}"))
            else:
                refused.append((target, f"no {META_ACTION_NAMES[target]} connection within {reach:.0f} m"))
        elif straight_continues(scene, lane_row, ahead, reach, rule.straight_deg):
            found.append(Counterfactual(target, f"straight lanes continue lane {lane_id} over {reach:.0f} m"))
        else:
            refused.append((target, "the lane does not continue straight"))
    return found, refused
