"""Run one SUMO simulation and read its outputs into flat numpy tables.

Outputs used: floating-car data as Parquet (every agent every step), the
lane-change log with maneuver start / end, and the traffic-light states saved
every step. SUMO's own coordinates are kept here (front bumper, navigational
degrees); :mod:`arma.data.sumo.convert` turns them into Waymo conventions.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from arma.data.sumo.binaries import SumoError, run_sumo_tool
from arma.data.sumo.network import SumoNet


@dataclass
class SimLog:
    """Rows sorted by (frame, agent). ``agent`` and ``lane`` index ``agent_names`` / ``lane_names``."""

    step_length: float
    num_frames: int
    frame: np.ndarray  # int64 [R]
    agent: np.ndarray  # int64 [R]
    x: np.ndarray  # float64 [R], front bumper
    y: np.ndarray  # float64 [R]
    angle: np.ndarray  # float64 [R], navigational degrees
    speed: np.ndarray  # float64 [R]
    lane: np.ndarray  # int64 [R], -1 for persons / off-lane
    agent_names: np.ndarray  # str [A]
    agent_vtype: np.ndarray  # str [A]
    lane_names: np.ndarray  # str [L]
    frame_start: np.ndarray  # int64 [F+1], rows of frame f: frame_start[f]:frame_start[f+1]
    lc_events: np.ndarray  # int64 [E, 3]: agent, frame, direction (+1 left, -1 right)
    lc_maneuvers: np.ndarray  # int64 [M, 4]: agent, start frame, end frame (inclusive), direction
    tls_states: dict[str, list[str]]  # tls id -> link state string per frame


def tls_additional(net: SumoNet, path: Path, dest: str) -> None:
    """Additional file asking SUMO to save every signal's state each step."""
    events = [f'<timedEvent type="SaveTLSStates" source="{t}" dest="{dest}"/>' for t in sorted(net.tls)]
    path.write_text("<additional>\n" + "\n".join(events) + "\n</additional>\n")


# Saved states keep SUMO's random streams and persons, with enough digits that a reload with the run's own seed
# continues the run (SUMO's default precision of 2 digits would move every vehicle).
STATE_OPTIONS = ("--save-state.precision", "8", "--save-state.transportables", "--save-state.rng")


def sumo_args(net: SumoNet, routes: Path, step_length: float, lateral_resolution: float, seed: int) -> list[str]:
    """Options every simulation of a network shares: network, demand, time step, sublane model, random seed."""
    return ["-n", str(net.path.resolve()), "-r", str(routes.resolve()),
            "--step-length", f"{step_length}", "--lateral-resolution", f"{lateral_resolution}", "--seed", str(seed),
            "--fcd-output.attributes", "x,y,angle,type,speed,lane",
            "--ignore-route-errors", "true", "--no-step-log", "true", "--no-warnings", "true",
            "--time-to-teleport", "-1", "--collision.action", "warn", "--threads", "1"]


def state_file(time: float) -> str:
    """Name of the state saved at ``time`` s (in the simulation's work folder)."""
    return f"state_{time:.1f}.xml"


def run_simulation(net: SumoNet, routes: Path, work_dir: Path, end: float, step_length: float,
                   lateral_resolution: float, seed: int, save_states: Sequence[float] = ()) -> SimLog:
    """Simulate ``[0, end)`` s and parse the outputs; ``save_states``: times whose full state is saved as
    :func:`state_file` (the state after the last step before that time, see :func:`resimulate`)."""
    add = work_dir / "tls.add.xml"
    tls_additional(net, add, "tls.xml")
    args = [*sumo_args(net, routes, step_length, lateral_resolution, seed), "-a", add.name,
            "--begin", "0", "--end", f"{end}", "--fcd-output", "fcd.parquet",
            "--lanechange-output", "lc.xml", "--lanechange-output.started", "--lanechange-output.ended"]
    if save_states:
        args += ["--save-state.times", ",".join(f"{t:.1f}" for t in save_states),
                 "--save-state.files", ",".join(state_file(t) for t in save_states), *STATE_OPTIONS]
    run_sumo_tool("sumo", args, work_dir)
    for name in ("fcd.parquet", "lc.xml"):
        if not (work_dir / name).is_file():
            raise SumoError(f"sumo finished but wrote no {name} in {work_dir}")
    num_frames = int(round(end / step_length))
    log = read_fcd(work_dir / "fcd.parquet", step_length, num_frames)
    log.lc_events, log.lc_maneuvers = _read_lane_changes(work_dir / "lc.xml", log, step_length)
    tls_file = work_dir / "tls.xml"
    log.tls_states = _read_tls_states(tls_file, step_length, num_frames) if net.tls else {}
    return log


def resimulate(net: SumoNet, routes: Path, work_dir: Path, time: float, frames: int, step_length: float,
               lateral_resolution: float, seed: int) -> SimLog:
    """Continue the run from its state saved at ``time`` for ``frames`` steps with the random seed ``seed``.

    The state holds the agents after frame ``round(time / step_length) - 1``; the log's frames are the next
    ``frames`` (frame numbers of the original run). With the original run's seed the reload replays that run
    (the saved random streams are advanced as far as the run had drawn them); another seed draws another future.
    """
    out = f"fcd_{time:.1f}_{seed}.parquet"
    args = [*sumo_args(net, routes, step_length, lateral_resolution, seed), "--load-state", state_file(time),
            "--begin", f"{time:.1f}", "--end", f"{time + frames * step_length:.1f}", "--fcd-output", out]
    run_sumo_tool("sumo", args, work_dir)
    log = read_fcd(work_dir / out, step_length, int(round(time / step_length)) + frames)
    (work_dir / out).unlink()
    return log


def read_fcd(path: Path, step_length: float, num_frames: int) -> SimLog:
    """The floating-car data (Parquet) of frames ``< num_frames``, without lane changes or signal states."""
    table = _strip_prefixes(pq.read_table(path))
    table = table.filter(pc.is_valid(table["id"]))  # empty time steps have a row without agent
    frame = np.rint(table["timestep_time"].to_numpy() / step_length).astype(np.int64)
    ids = pc.dictionary_encode(table["id"]).combine_chunks()
    lanes = pc.dictionary_encode(pc.fill_null(table["lane"], "")).combine_chunks()
    agent = ids.indices.to_numpy().astype(np.int64)
    order = np.lexsort((agent, frame))
    frame, agent = frame[order], agent[order]
    names = np.asarray(ids.dictionary.to_pylist(), dtype=np.str_)
    vtype_rows = table["type"].to_numpy(zero_copy_only=False)[order]
    vtypes = np.empty(len(names), dtype=object)
    vtypes[agent] = vtype_rows
    lane_names = np.asarray(lanes.dictionary.to_pylist(), dtype=np.str_)
    lane = lanes.indices.to_numpy().astype(np.int64)[order]
    lane[lane_names[lane] == ""] = -1
    keep = frame < num_frames
    counts = np.bincount(frame[keep], minlength=num_frames)
    return SimLog(
        step_length=step_length, num_frames=num_frames, frame=frame[keep], agent=agent[keep],
        x=_col(table, "x", order)[keep], y=_col(table, "y", order)[keep],
        angle=_col(table, "angle", order)[keep], speed=_col(table, "speed", order)[keep],
        lane=lane[keep], agent_names=names, agent_vtype=vtypes.astype(np.str_), lane_names=lane_names,
        frame_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        lc_events=np.zeros((0, 3), np.int64), lc_maneuvers=np.zeros((0, 4), np.int64), tls_states={},
    )


def _strip_prefixes(table: pa.Table) -> pa.Table:
    """Column names without the element prefix: SUMO names the columns after the first element it wrote
    (``vehicle_x`` or ``person_x``), while the rows hold vehicles and persons alike."""
    names = [n.split("_", 1)[1] if n.startswith(("vehicle_", "person_")) else n for n in table.column_names]
    if len(set(names)) != len(names) or "id" not in names:
        raise SumoError(f"unexpected FCD columns {table.column_names}")
    return table.rename_columns(names)


def _col(table: pa.Table, name: str, order: np.ndarray) -> np.ndarray:
    return table[name].to_numpy().astype(np.float64)[order]


_LC_RE = re.compile(r'<(change|changeStarted|changeEnded) id="([^"]+)" [^>]*?time="([-0-9.]+)"'
                    r'[^>]*? dir="(-?\d+)"')


def _read_lane_changes(path: Path, log: SimLog, step_length: float,
                       unfinished_tail: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Lane switches (SUMO's ``change``) and the maneuvers (start..end) that contain one.

    A maneuver SUMO never reports as ended (the agent left, or a new maneuver began) is closed at the
    next start, the agent's last frame, or ``unfinished_tail`` s after its switch, whichever is first.
    """
    index = {name: i for i, name in enumerate(log.agent_names.tolist())}
    last_frame = np.zeros(len(index), np.int64)
    np.maximum.at(last_frame, log.agent, log.frame)
    tail = int(round(unfinished_tail / step_length))
    events: list[tuple[int, int, int]] = []
    maneuvers: list[tuple[int, int, int, int]] = []
    open_start: dict[int, int] = {}
    pending: dict[int, tuple[int, int]] = {}  # agent -> (first switch frame, direction)

    def close(a: int, end: int) -> None:
        start = open_start.pop(a)
        if a in pending:
            switch, d = pending.pop(a)
            maneuvers.append((a, start, max(end, switch), d))

    for kind, name, time, direction in _LC_RE.findall(path.read_text()):
        if name not in index:
            continue
        a, f = index[name], int(round(float(time) / step_length))
        if kind == "changeStarted":
            if a in open_start:
                close(a, min(f - 1, pending.get(a, (f, 0))[0] + tail))
            open_start[a] = f
        elif kind == "change":
            d = 1 if int(direction) > 0 else -1
            events.append((a, f, d))
            open_start.setdefault(a, f)
            pending.setdefault(a, (f, d))
        elif a in open_start:
            close(a, f)
    for a in list(open_start):
        close(a, min(int(last_frame[a]), pending.get(a, (0, 0))[0] + tail))
    return (np.asarray(events, np.int64).reshape(-1, 3), np.asarray(maneuvers, np.int64).reshape(-1, 4))


_TLS_STATE_RE = re.compile(r'<tlsState time="([-0-9.]+)" id="([^"]+)"[^>]*? state="([^"]+)"')


def _read_tls_states(path: Path, step_length: float, num_frames: int) -> dict[str, list[str]]:
    """State string per frame for every signal (held from its last record)."""
    if not path.is_file():
        raise SumoError(f"sumo wrote no traffic-light states to {path}")
    records: dict[str, list[tuple[int, str]]] = {}
    for time, tls_id, state in _TLS_STATE_RE.findall(path.read_text()):
        records.setdefault(tls_id, []).append((int(round(float(time) / step_length)), state))
    out: dict[str, list[str]] = {}
    for tls_id, rec in records.items():
        frames = np.array([f for f, _ in rec])
        idx = np.clip(np.searchsorted(frames, np.arange(num_frames), side="right") - 1, 0, len(rec) - 1)
        out[tls_id] = [rec[i][1] for i in idx]
    return out
