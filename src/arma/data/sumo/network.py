"""Road networks: generate with ``netgenerate`` and parse the ``.net.xml`` SUMO writes.

Only what the map conversion, the demand and the ground truth need is parsed:
lanes (normal and internal) with shapes, widths, speeds and permissions, edges,
connections (with their via lanes, direction codes and signal links),
junction shapes, and the static traffic-light programs.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from arma.data.sumo.binaries import run_sumo_tool

_VEHICLE_CLASSES = frozenset({"passenger", "truck", "bus", "delivery", "bicycle", "motorcycle", "private",
                              "emergency", "taxi", "coach", "trailer", "evehicle"})


@dataclass
class Lane:
    id: str
    edge: str
    index: int
    shape: np.ndarray  # float64 [n, 2]
    width: float
    speed: float
    allowed: frozenset[str] | None  # None = everything
    internal: bool

    def allows(self, vclass: str) -> bool:
        return self.allowed is None or vclass in self.allowed

    @property
    def drivable(self) -> bool:
        """A lane for vehicles or bicycles (not a sidewalk)."""
        return self.allowed is None or bool(self.allowed & _VEHICLE_CLASSES)


@dataclass
class Edge:
    id: str
    from_node: str
    to_node: str
    function: str  # "" normal, "internal", "crossing", "walkingarea"
    lanes: list[Lane] = field(default_factory=list)


@dataclass
class Connection:
    from_lane: str
    to_lane: str
    via: str | None
    direction: str  # s, l, r, t, L, R (or "" for internal-to-internal)
    tls: str | None
    link_index: int


@dataclass
class Junction:
    id: str
    type: str
    shape: np.ndarray  # float64 [n, 2]
    inc_lanes: list[str]


@dataclass
class TlsProgram:
    id: str
    offset: float
    durations: np.ndarray  # float64 [phases]
    states: list[str]


@dataclass
class SumoNet:
    path: Path
    lanes: dict[str, Lane]
    edges: dict[str, Edge]
    connections: list[Connection]
    junctions: dict[str, Junction]
    tls: dict[str, TlsProgram]

    def normal_edges(self) -> list[Edge]:
        return [e for e in self.edges.values() if e.function == ""]

    @cached_property
    def internal_next(self) -> dict[str, str]:
        """The junction lane after each junction lane where SUMO splits a connection at an internal junction
        (the ``via`` of the internal connection leaving it)."""
        return {c.from_lane: c.via for c in self.connections
                if c.via and c.from_lane in self.lanes and self.lanes[c.from_lane].internal}

    def reverse_edge(self, edge: Edge) -> Edge | None:
        """The opposite-direction edge between the same two junctions, if any."""
        for e in self.normal_edges():
            if e.from_node == edge.to_node and e.to_node == edge.from_node:
                return e
        return None


def _shape(text: str) -> np.ndarray:
    return np.array([[float(v) for v in p.split(",")[:2]] for p in text.split()], dtype=np.float64)


def _permissions(el: ET.Element) -> frozenset[str] | None:
    allow, disallow = el.get("allow"), el.get("disallow")
    if allow is not None:
        return frozenset(allow.split()) if allow != "all" else None
    if disallow is not None:
        everything = _VEHICLE_CLASSES | {"pedestrian"}
        return frozenset(everything - set(disallow.split()))
    return None


def parse_net(path: str | Path) -> SumoNet:
    """Parse a SUMO network file."""
    root = ET.parse(path).getroot()
    lanes: dict[str, Lane] = {}
    edges: dict[str, Edge] = {}
    for e in root.iter("edge"):
        function = e.get("function", "")
        edge = Edge(e.get("id"), e.get("from", ""), e.get("to", ""), function)
        for ln in e.iter("lane"):
            lane = Lane(ln.get("id"), edge.id, int(ln.get("index")), _shape(ln.get("shape")),
                        float(ln.get("width", 3.2)), float(ln.get("speed")), _permissions(ln),
                        function == "internal")
            edge.lanes.append(lane)
            lanes[lane.id] = lane
        edges[edge.id] = edge
    connections = [
        Connection(f"{c.get('from')}_{c.get('fromLane')}", f"{c.get('to')}_{c.get('toLane')}", c.get("via"),
                   c.get("dir", ""), c.get("tl"), int(c.get("linkIndex", -1)))
        for c in root.iter("connection")
    ]
    junctions = {
        j.get("id"): Junction(j.get("id"), j.get("type"), _shape(j.get("shape", "")) if j.get("shape")
                              else np.zeros((0, 2)), j.get("incLanes", "").split())
        for j in root.iter("junction") if j.get("type") != "internal"
    }
    tls = {
        t.get("id"): TlsProgram(t.get("id"), float(t.get("offset", 0)),
                                np.array([float(p.get("duration")) for p in t.iter("phase")]),
                                [p.get("state") for p in t.iter("phase")])
        for t in root.iter("tlLogic")
    }
    return SumoNet(Path(path), lanes, edges, connections, junctions, tls)


def generate_net(out: Path, kind: str, lanes: int, random_lanes: bool, seed: int, grid_junctions: int,
                 grid_length: float, rand_iterations: int, rand_min_distance: float, rand_max_distance: float,
                 junction_type: str, tls_guess_threshold: float, turnarounds: bool, work_dir: Path) -> Path:
    """Run netgenerate for a grid or random network with sidewalks, crossings and static signals."""
    args: list[str] = []
    if kind == "grid":
        args += ["--grid", "--grid.number", str(grid_junctions), "--grid.length", str(grid_length),
                 "--grid.attach-length", str(grid_length * 0.75), "-j", junction_type]
    elif kind == "rand":
        args += ["--rand", "--rand.iterations", str(rand_iterations), "--rand.min-distance",
                 str(rand_min_distance), "--rand.max-distance", str(rand_max_distance), "--rand.min-angle", "60",
                 "--default-junction-type", "allway_stop", "--tls.guess", "--tls.guess.threshold",
                 str(tls_guess_threshold)]
    else:
        raise ValueError(f"unknown network kind {kind!r} (data.network.kinds takes grid, rand)")
    return netgenerate(out, args, lanes, random_lanes, seed, turnarounds, work_dir)


def netgenerate(out: Path, kind_args: list[str], lanes: int, random_lanes: bool, seed: int, turnarounds: bool,
                work_dir: Path) -> Path:
    """Run netgenerate with ``kind_args`` (the network kind and its options) plus the options every network shares:
    ``lanes`` per direction (each edge drawn in [1, lanes] with ``random_lanes``), sidewalks, crossings, static
    signals and turnarounds unless disabled."""
    args = ["--seed", str(seed), "-L", str(lanes), "--tls.default-type", "static",
            "--sidewalks.guess", "--crossings.guess", "-o", str(out), *kind_args]
    if random_lanes:
        args.append("--random-lanenumber")
    if not turnarounds:
        args.append("--no-turnarounds")
    run_sumo_tool("netgenerate", args, work_dir)
    return out


_TLS_RE = re.compile(r'(<tlLogic id="([^"]+)"[^>]*?offset=")([-0-9.]+)(")')


def randomize_tls_offsets(path: Path, rng: np.random.Generator) -> dict[str, float]:
    """Shift every static program by a random offset so junctions are not in sync."""
    text = path.read_text()
    cycles = {t.id: float(t.durations.sum()) for t in parse_net(path).tls.values()}
    offsets: dict[str, float] = {}

    def shift(m: re.Match[str]) -> str:
        offsets[m.group(2)] = float(np.round(rng.uniform(0, cycles[m.group(2)])))
        return f"{m.group(1)}{offsets[m.group(2)]:g}{m.group(4)}"

    path.write_text(_TLS_RE.sub(shift, text))
    return offsets
