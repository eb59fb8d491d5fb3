"""Cut a simulation into 91-frame windows and convert each chosen ego's surroundings into a Scene.

Waymo conventions: box center (SUMO reports the front bumper, so the center is
half a length back along the body axis), heading in radians counter-clockwise
from +x (SUMO: navigational degrees, 0 = north, clockwise), velocity vector
from speed and heading, sizes from the vehicle types.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from arma.data.codes import AgentType, SignalState
from arma.data.scene import CURRENT_INDEX, HEADING, HEIGHT, LENGTH, NUM_STEPS, VX, VY, Scene, X, Y
from arma.data.sumo.demand import VehicleType
from arma.data.sumo.map_build import NetMap, signal_state_code
from arma.data.sumo.simulate import SimLog

# Ego maneuver categories, rarest first (the order breaks ties when balancing).
MANEUVERS = ("u_turn", "turn_left", "turn_right", "lane_change_left", "lane_change_right", "stop_at_red",
             "stationary", "keep_lane")
# Junction connection directions (map_build.CONN_DIR_CODES) of each turning category, by priority.
_TURN_CODES = {"u_turn": (4,), "turn_left": (2, 5), "turn_right": (3, 6)}
_STOP_SPEED = 0.3  # m/s: below this a vehicle counts as stopped (the paper's stationary threshold)
# A maneuver tags the ego only when more than this share of it lies in the future frames: "most of it".
FUTURE_SHARE = 0.5
# m travelled over the 8 s future: less (0.6 m/s on average, a walking pace) shows no maneuver, only waiting.
STATIONARY_PATH_M = 5.0
# m of lateral motion over a whole lane-change maneuver: less is noise (SUMO switched a straddling car's lane), so
# the share of its frames in the future decides instead.
LATERAL_NOISE_M = 0.1
FUTURE = slice(CURRENT_INDEX + 1, NUM_STEPS)  # the frames a tag describes (WOMD's 8 s to predict)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _lane_offsets(line: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Signed offset (m, left positive) of points ``xy`` [P, 2] from polyline ``line`` [n >= 2, 2]."""
    a, ab = line[:-1], np.diff(line, axis=0)  # [S, 2]
    length2 = np.maximum((ab ** 2).sum(-1), 1e-12)
    u = np.clip(((xy[:, None] - a[None]) * ab[None]).sum(-1) / length2, 0.0, 1.0)  # [P, S]
    k = np.linalg.norm(xy[:, None] - (a[None] + u[..., None] * ab[None]), axis=-1).argmin(axis=1)  # nearest segment
    rel = xy - a[k]
    return (ab[k, 0] * rel[:, 1] - ab[k, 1] * rel[:, 0]) / np.sqrt(length2[k])


@dataclass
class _Passages:
    """Every vehicle's passages through a turning junction connection, from its front entering the connector
    to its rear leaving it (its front one body length past the end): SUMO's heading points from the rear to the
    front bumper, so only then is the turn complete. ``*_row`` index the SimLog rows in track order."""

    agent: np.ndarray  # int64 [P]
    code: np.ndarray  # int8 [P], connection direction
    first_row: np.ndarray  # int64 [P], first row on the connector
    last_row: np.ndarray  # int64 [P], the rear's first row past it (or the track's last row)
    turning: np.ndarray  # float64 [P], rad, heading change over the whole passage (left positive)


@dataclass(frozen=True)
class WindowConfig:
    warmup: float
    stride: float
    egos_per_window: int
    max_ego_repeats: int
    agent_radius: float
    max_agents: int
    map_radius: float
    num_predict: int


@dataclass
class _Window:
    """Dense arrays of every agent present in one window."""

    start: int
    agents: np.ndarray  # int64 [A], SimLog agent codes
    state: np.ndarray  # float32 [A, T, 9]
    valid: np.ndarray  # bool [A, T]
    speed: np.ndarray  # float32 [A, T]
    lane: np.ndarray  # int64 [A, T], SimLog lane codes (-1 none)
    lc_event: np.ndarray  # int8 [A, T]
    lc_maneuver: np.ndarray  # int8 [A, T]


def waymo_states(log: SimLog, length: np.ndarray) -> np.ndarray:
    """Every FCD row in Waymo conventions: float32 [R, 6] box centre x, y, heading (rad, CCW from +x), vx, vy,
    speed; ``length`` [A_all] per agent of the log (SUMO reports the front bumper)."""
    yaw = np.radians(90.0 - log.angle)
    half = length[log.agent].astype(np.float64) / 2
    cx, cy = log.x - half * np.cos(yaw), log.y - half * np.sin(yaw)
    heading = (yaw + np.pi) % (2 * np.pi) - np.pi
    return np.stack([cx, cy, heading, log.speed * np.cos(heading), log.speed * np.sin(heading),
                     log.speed], axis=1).astype(np.float32)


class SceneBuilder:
    """Turns one simulation (log + map) into Scenes with balanced ego maneuvers."""

    def __init__(self, log: SimLog, net_map: NetMap, vtypes: list[VehicleType], cfg: WindowConfig,
                 rng: np.random.Generator, scenario_prefix: str, network_name: str):
        self.log, self.map, self.cfg, self.rng = log, net_map, cfg, rng
        self.prefix, self.network_name = scenario_prefix, network_name
        by_id = {vt.id: vt for vt in vtypes}
        unknown = sorted(set(log.agent_vtype.tolist()) - by_id.keys())
        if unknown:
            raise ValueError(f"simulation output has vehicle types {unknown} not in data.demand.vehicle_types")
        vts = [by_id[v] for v in log.agent_vtype.tolist()]
        self.agent_type = np.array([vt.agent_type for vt in vts], np.int8)  # [A_all]
        self.agent_size = np.array([[vt.length, vt.width, vt.height] for vt in vts], np.float32)  # [A_all, 3]
        self.rows_state = waymo_states(log, self.agent_size[:, 0])  # float32 [R, 6]: x, y, heading, vx, vy, speed
        self.lane_map_id = np.array([net_map.lane_map_id.get(n, -1) for n in log.lane_names.tolist()] + [-1],
                                    np.int64)  # [L+1], last entry for code -1
        self.lane_dir = np.array([net_map.lane_conn_dir.get(n, 0) for n in log.lane_names.tolist()] + [0],
                                 np.int8)
        self.signal_codes = self._signal_codes()  # int8 [F, S]
        self.lane_red = self._lane_red()  # bool [L+1, F]
        self.lane_internal = np.array([n.startswith(":") for n in log.lane_names.tolist()] + [True])  # junction lanes
        self.map_dir = {net_map.lane_map_id[n]: d for n, d in net_map.lane_conn_dir.items()}  # map id -> direction
        self.track = np.lexsort((log.frame, log.agent))  # [R]: rows of each agent's track, frame order
        self.track_start = np.searchsorted(log.agent[self.track], np.arange(len(log.agent_names) + 1))  # [A_all+1]
        self.passages = self._passages()
        mv = log.lc_maneuvers[np.argsort(log.lc_maneuvers[:, 0], kind="stable")]
        self.lc_by_agent = mv, np.searchsorted(mv[:, 0], np.arange(len(log.agent_names) + 1))
        self.lc_lateral = [self._lateral_motion(*row) for row in mv.tolist()]
        self.counts = dict.fromkeys(MANEUVERS, 0)
        self.ego_uses: dict[int, int] = {}

    def _signal_codes(self) -> np.ndarray:
        m, f = self.map, self.log.num_frames
        out = np.zeros((f, len(m.signal_tls)), np.int8)
        lut = {(c, left): signal_state_code(c, left) for c in "GgyurosO" for left in (False, True)}
        for tls_id in sorted(set(m.signal_tls)):
            states = self.log.tls_states.get(tls_id)
            if states is None:
                continue
            chars = np.array([list(s) for s in states])  # [F, links]
            for s in np.flatnonzero([t == tls_id for t in m.signal_tls]):
                col = chars[:, m.signal_link[s]]
                out[:, s] = [lut.get((c, bool(m.signal_leftish[s])), SignalState.UNKNOWN) for c in col]
        return out

    def _lane_red(self) -> np.ndarray:
        names = self.log.lane_names.tolist()
        red = np.zeros((len(names) + 1, self.log.num_frames), bool)
        stop = np.isin(self.signal_codes, [SignalState.STOP, SignalState.ARROW_STOP])  # [F, S]
        for i, name in enumerate(names):
            sig = self.map.lane_signals.get(name)
            if sig:
                red[i] = stop[:, sig].all(axis=1)
        return red

    def _passages(self) -> _Passages:
        """Passages of every track (rows in ``self.track`` order); also sets the tracks' accumulated heading."""
        log, rows = self.log, self.track
        agent = log.agent[rows]
        first = np.ones(rows.shape[0], bool)
        first[1:] = agent[1:] != agent[:-1]
        step = _wrap(np.diff(self.rows_state[rows, 2].astype(np.float64), prepend=0.0))
        step[first] = 0.0
        self.track_heading = np.cumsum(step)  # [R], rad: after each row's step
        self.track_heading_before = self.track_heading - step  # [R]: before it
        moved = np.hypot(np.diff(log.x[rows], prepend=0.0), np.diff(log.y[rows], prepend=0.0))
        moved[first] = 0.0
        path = np.cumsum(moved)  # front bumper, nondecreasing over all rows
        code = self.lane_dir[log.lane[rows]]
        change = first.copy()
        change[1:] |= code[1:] != code[:-1]
        run_first = np.flatnonzero(change)
        run_last = np.append(run_first[1:], rows.shape[0]) - 1
        keep = np.isin(code[run_first], [c for codes in _TURN_CODES.values() for c in codes])
        run_first, run_last, who = run_first[keep], run_last[keep], agent[run_first[keep]]
        track_last = self.track_start[who + 1] - 1
        clear = np.searchsorted(path, path[run_last] + self.agent_size[who, 0], side="left")
        last = np.minimum(clear, track_last)
        turning = self.track_heading[last] - self.track_heading_before[run_first]
        for k in np.flatnonzero(clear > track_last):  # the track ends before the rear is out: the lane shape's angle
            nominal = self._connector_turning(int(log.lane[rows[run_first[k]]]))
            turning[k] = nominal if abs(nominal) > abs(turning[k]) else turning[k]
        return _Passages(who.astype(np.int64), code[run_first], run_first, last, turning)

    def _connector_turning(self, lane: int) -> float:
        """Nominal heading change (rad) of the connection that junction lane ``lane`` (SimLog code) starts: from the
        end of the lane before it, along its shape and those of the junction lanes of the same direction after it, to
        the start of the lane after the junction."""
        m, d = self.map, int(self.lane_dir[lane])
        feature = int(self.lane_map_id[lane])

        def shape(k: int) -> np.ndarray:
            return m.points[m.offsets[k]:m.offsets[k + 1], :2].astype(np.float64)

        before = [e for e in m.entry[feature].tolist() if e not in self.map_dir]
        shapes, seen = [shape(before[0])[-2:]] if before else [], set()
        while feature >= 0 and feature not in seen:
            seen.add(feature)
            shapes.append(shape(feature))
            after = m.exit[feature].tolist()
            onward = [e for e in after if self.map_dir.get(e) == d]
            if not onward and after and after[0] not in self.map_dir:
                shapes.append(shape(after[0])[:2])
            feature = onward[0] if onward else -1
        seg = np.diff(np.concatenate(shapes), axis=0)
        seg = seg[np.linalg.norm(seg, axis=1) > 1e-6]
        return float(_wrap(np.diff(np.arctan2(seg[:, 1], seg[:, 0]))).sum()) if seg.shape[0] > 1 else 0.0

    def _lateral_motion(self, agent: int, start: int, end: int, direction: int) -> np.ndarray:
        """Lateral position (m, towards ``direction``) of a lane-change maneuver's box centre at frames ``start - 1``
        to ``end``: each step's sideways motion relative to the lane the agent was on, summed (junction lanes and
        lanes off the map add nothing)."""
        lo = max(self._track_row(agent, start - 1), int(self.track_start[agent]))
        rows = self.track[lo:self._track_row(agent, end + 1)]
        if rows.size == 0:  # logged after the agent's last FCD frame
            return np.zeros(end - start + 2)
        xy, lane = self.rows_state[rows, :2].astype(np.float64), self.log.lane[rows]
        step = np.zeros(rows.shape[0])
        m = self.map
        for code in np.unique(lane[:-1]):
            feature = int(self.lane_map_id[code])
            if feature < 0 or self.lane_internal[code] or m.offsets[feature + 1] - m.offsets[feature] < 2:
                continue
            j = np.flatnonzero(lane[:-1] == code)  # steps j -> j + 1 made from this lane
            line = m.points[m.offsets[feature]:m.offsets[feature + 1], :2].astype(np.float64)
            step[j + 1] = _lane_offsets(line, xy[j + 1]) - _lane_offsets(line, xy[j])
        position = np.cumsum(step) * direction
        return np.interp(np.arange(start - 1, end + 1), self.log.frame[rows], position)  # held before the track

    def window_starts(self) -> list[int]:
        dt = self.log.step_length
        first, stride = int(round(self.cfg.warmup / dt)), max(int(round(self.cfg.stride / dt)), 1)
        return list(range(first, self.log.num_frames - NUM_STEPS + 1, stride))

    def scenes(self) -> Iterator[Scene]:
        for start in self.window_starts():
            window = self._window(start)
            for ego, maneuver in self._choose_egos(window):
                yield self._scene(window, ego, maneuver)

    def _window(self, start: int) -> _Window:
        log = self.log
        r0, r1 = log.frame_start[start], log.frame_start[start + NUM_STEPS]
        agents, local = np.unique(log.agent[r0:r1], return_inverse=True)
        t = log.frame[r0:r1] - start
        a_n = agents.shape[0]
        state = np.zeros((a_n, NUM_STEPS, 9), np.float32)
        rows = self.rows_state[r0:r1]
        state[local, t, X], state[local, t, Y], state[local, t, HEADING] = rows[:, 0], rows[:, 1], rows[:, 2]
        state[local, t, VX], state[local, t, VY] = rows[:, 3], rows[:, 4]
        valid = np.zeros((a_n, NUM_STEPS), bool)
        valid[local, t] = True
        state[:, :, LENGTH:HEIGHT + 1] = np.where(valid[..., None], self.agent_size[agents][:, None, :], 0.0)
        speed = np.zeros((a_n, NUM_STEPS), np.float32)
        speed[local, t] = rows[:, 5]
        lane = np.full((a_n, NUM_STEPS), -1, np.int64)
        lane[local, t] = log.lane[r0:r1]
        lc_event, lc_maneuver = self._lane_change_arrays(agents, start)
        return _Window(start, agents, state, valid, speed, lane, lc_event, lc_maneuver)

    def _lane_change_arrays(self, agents: np.ndarray, start: int) -> tuple[np.ndarray, np.ndarray]:
        pos = {int(a): i for i, a in enumerate(agents)}
        event = np.zeros((agents.shape[0], NUM_STEPS), np.int8)
        maneuver = np.zeros_like(event)
        ev = self.log.lc_events
        sel = (ev[:, 1] >= start) & (ev[:, 1] < start + NUM_STEPS) & np.isin(ev[:, 0], agents)
        for a, f, d in ev[sel]:
            event[pos[int(a)], f - start] = d
        mv = self.log.lc_maneuvers
        sel = (mv[:, 2] >= start) & (mv[:, 1] < start + NUM_STEPS) & np.isin(mv[:, 0], agents)
        for a, f0, f1, d in mv[sel]:
            maneuver[pos[int(a)], max(f0 - start, 0):min(f1 - start, NUM_STEPS - 1) + 1] = d
        return event, maneuver

    def maneuver(self, w: _Window, i: int) -> str:
        """Category of agent ``i``'s future (frames 11..90), by priority. A U-turn, turn or lane change counts only
        when more than FUTURE_SHARE of it lies in the future (of the heading change over its whole passage through
        the junction connector, which may begin before the window or end after it; of the lateral motion over SUMO's
        lane-change maneuver, start to end), and only for a vehicle that travels at least STATIONARY_PATH_M.
        Otherwise: stopped at a red light (stop_at_red), else keep_lane, or stationary when it did not travel."""
        moved = self._future_path(w, i) >= STATIONARY_PATH_M
        if moved:
            category = self._future_turn(w, i) or self._future_lane_change(w, i)
            if category:
                return category
        frames = np.arange(w.start + FUTURE.start, w.start + NUM_STEPS)
        stopped = w.speed[i, FUTURE] < _STOP_SPEED
        if np.any(stopped & self.lane_red[w.lane[i, FUTURE], frames]):
            return "stop_at_red"
        return "keep_lane" if moved else "stationary"

    @staticmethod
    def _future_path(w: _Window, i: int) -> float:
        """Metres agent ``i``'s box centre travels from the current frame to the window's end."""
        xy = w.state[i, CURRENT_INDEX:, X:Y + 1].astype(np.float64)
        return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())

    def _track_row(self, agent: int, frame: int) -> int:
        """Row (``self.track`` order) of ``agent`` at ``frame``, or of its first frame after it."""
        lo, hi = self.track_start[agent], self.track_start[agent + 1]
        return int(lo + np.searchsorted(self.log.frame[self.track[lo:hi]], frame))

    def _future_turn(self, w: _Window, i: int) -> str | None:
        agent, p = int(w.agents[i]), self.passages
        lo, hi = np.searchsorted(p.agent, [agent, agent + 1])
        if lo == hi:
            return None
        r0 = self._track_row(agent, w.start + FUTURE.start)
        r1 = self._track_row(agent, w.start + NUM_STEPS) - 1  # last future row
        for category, codes in _TURN_CODES.items():
            for k in range(lo, hi):
                a, b = max(int(p.first_row[k]), r0), min(int(p.last_row[k]), r1)
                if p.code[k] not in codes or b < a:
                    continue
                inside = self.track_heading[b] - self.track_heading_before[a]
                if inside * np.sign(p.turning[k]) > FUTURE_SHARE * abs(p.turning[k]):
                    return category
        return None

    def _future_lane_change(self, w: _Window, i: int) -> str | None:
        """A lane-change maneuver more than FUTURE_SHARE of whose lateral motion (of its frames, where it shows less
        than LATERAL_NOISE_M) lies in the future; left before right."""
        agent = int(w.agents[i])
        mv, first = self.lc_by_agent
        f0, f1 = w.start + FUTURE.start, w.start + NUM_STEPS - 1
        mostly = {1: False, -1: False}
        for j in range(first[agent], first[agent + 1]):
            _, start, end, direction = mv[j].tolist()
            if end < f0 or start > f1:
                continue
            a, b = max(start, f0), min(end, f1)
            lateral = self.lc_lateral[j]
            if lateral[-1] - lateral[0] > LATERAL_NOISE_M:  # lateral[k]: frame start - 1 + k
                share = (lateral[b - start + 1] - lateral[a - start]) / (lateral[-1] - lateral[0])
            else:
                share = (b - a + 1) / (end - start + 1)
            mostly[direction] |= share > FUTURE_SHARE
        if mostly[1]:
            return "lane_change_left"
        if mostly[-1]:
            return "lane_change_right"
        return None

    def _choose_egos(self, w: _Window) -> list[tuple[int, str]]:
        """Vehicles valid over the whole window, rarest maneuver category first."""
        full = np.flatnonzero(w.valid.all(axis=1) & (self.agent_type[w.agents] == AgentType.VEHICLE))
        full = [int(i) for i in full if self.ego_uses.get(int(w.agents[i]), 0) < self.cfg.max_ego_repeats]
        by_cat: dict[str, list[int]] = {}
        for i in full:
            by_cat.setdefault(self.maneuver(w, i), []).append(i)
        chosen: list[tuple[int, str]] = []
        while by_cat and len(chosen) < self.cfg.egos_per_window:
            cat = min(by_cat, key=lambda c: (self.counts[c], MANEUVERS.index(c)))
            pool = by_cat[cat]
            chosen.append((pool.pop(int(self.rng.integers(len(pool)))), cat))
            self.counts[cat] += 1
            agent = int(w.agents[chosen[-1][0]])
            self.ego_uses[agent] = self.ego_uses.get(agent, 0) + 1
            if not pool:
                del by_cat[cat]
        return chosen

    def _scene(self, w: _Window, ego: int, maneuver: str) -> Scene:
        cfg = self.cfg
        ego_xy = w.state[ego, CURRENT_INDEX, X:Y + 1]
        dist = np.linalg.norm(w.state[:, :, X:Y + 1] - ego_xy, axis=-1)  # [A, T]
        dist = np.where(w.valid, dist, np.inf).min(axis=1)
        dist[ego] = -1.0
        near = np.flatnonzero(dist <= cfg.agent_radius)
        sel = near[np.argsort(dist[near], kind="stable")][:cfg.max_agents]  # ego first
        keep_map = self._map_selection(w.state[ego, ::10, X:Y + 1])
        m = self.map
        kept_ids = m.ids[keep_map]
        sig = np.flatnonzero(np.isin(m.signal_lane, kept_ids))
        lane_id = self.lane_map_id[w.lane[sel]]  # [n, T]
        lane_id = np.where(np.isin(lane_id, kept_ids), lane_id, -1)
        valid = w.valid[sel]
        cur_ok = valid[:, CURRENT_INDEX] & (self.agent_type[w.agents[sel]] != AgentType.UNSET)
        predict = np.flatnonzero(cur_ok)[:cfg.num_predict].astype(np.int64)
        frames = slice(w.start, w.start + NUM_STEPS)
        points = [m.points[m.offsets[k]:m.offsets[k + 1]] for k in keep_map]
        name = str(self.log.agent_names[w.agents[ego]])
        return Scene(
            scenario_id=f"{self.prefix}-{w.start:05d}-{name}",
            timestamps=np.round(np.arange(NUM_STEPS) * self.log.step_length, 6).astype(np.float64),
            current_index=CURRENT_INDEX,
            agent_id=w.agents[sel].astype(np.int64),
            agent_type=self.agent_type[w.agents[sel]],
            agent_state=w.state[sel],
            agent_valid=valid,
            ego_index=0,
            predict_index=predict,
            interest_index=np.zeros(0, np.int64),
            map_points=np.concatenate(points).astype(np.float32),
            map_offsets=np.concatenate([[0], np.cumsum([p.shape[0] for p in points])]).astype(np.int64),
            map_id=kept_ids.astype(np.int64),
            map_type=m.types[keep_map],
            map_speed_limit=m.speed_limit[keep_map],
            map_entry=m.entry.select(keep_map, kept_ids),
            map_exit=m.exit.select(keep_map, kept_ids),
            map_left=m.left.select(keep_map, kept_ids),
            map_right=m.right.select(keep_map, kept_ids),
            map_stop_lanes=m.stop_lanes.select(keep_map, kept_ids),
            signal_lane_id=m.signal_lane[sig],
            signal_state=self.signal_codes[frames][:, sig],
            signal_stop_point=m.signal_stop_point[sig],
            extras={
                "sumo_lane_id": lane_id.astype(np.int64),
                "sumo_lc_event": w.lc_event[sel],
                "sumo_lc_maneuver": w.lc_maneuver[sel],
                "sumo_conn_dir": self.lane_dir[w.lane[sel]],
                "sumo_agent_name": self.log.agent_names[w.agents[sel]].astype(np.str_),
                "sumo_ego_maneuver": np.asarray(maneuver, np.str_),
                "sumo_network": np.asarray(self.network_name, np.str_),
                "sumo_window_start_s": np.asarray(w.start * self.log.step_length, np.float64),
            },
        )

    def _map_selection(self, route_xy: np.ndarray) -> np.ndarray:
        """Features with a point within ``map_radius`` of the ego's sampled route. ``route_xy``: [R, 2]."""
        m = self.map
        d = np.full(m.points.shape[0], np.inf, np.float32)
        for p in route_xy:
            d = np.minimum(d, np.linalg.norm(m.points[:, :2] - p, axis=1))
        per_feature = np.minimum.reduceat(d, m.offsets[:-1])
        return np.flatnonzero(per_feature <= self.cfg.map_radius)
