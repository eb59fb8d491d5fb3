"""Mixed traffic demand: vehicle types and fringe-to-fringe trips, written as a SUMO route file."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from arma.data.codes import AgentType
from arma.data.sumo.network import Edge, SumoNet

PEDESTRIAN_TYPE = "pedestrian"


@dataclass(frozen=True)
class VehicleType:
    id: str
    vclass: str
    length: float
    width: float
    height: float
    weight: float

    @property
    def agent_type(self) -> AgentType:
        if self.vclass == "bicycle":
            return AgentType.CYCLIST
        if self.vclass == "pedestrian":
            return AgentType.PEDESTRIAN
        return AgentType.VEHICLE


def vehicle_types(cfg: Sequence[Mapping[str, Any]], pedestrian: Mapping[str, Any]) -> list[VehicleType]:
    """Vehicle types from config, plus the pedestrian type (last)."""
    types = [VehicleType(t["id"], t["vclass"], float(t["length"]), float(t["width"]), float(t["height"]),
                         float(t["weight"])) for t in cfg]
    types.append(VehicleType(PEDESTRIAN_TYPE, "pedestrian", float(pedestrian["length"]),
                             float(pedestrian["width"]), float(pedestrian["height"]), 0.0))
    return types


def _is_source(net: SumoNet, edge: Edge) -> bool:
    """The edge starts at a dead end (no other way into its start node)."""
    incoming = [e for e in net.normal_edges() if e.to_node == edge.from_node and e.from_node != edge.to_node]
    return not incoming


def _is_sink(net: SumoNet, edge: Edge) -> bool:
    outgoing = [e for e in net.normal_edges() if e.from_node == edge.to_node and e.to_node != edge.from_node]
    return not outgoing


def _allows(edge: Edge, vclass: str) -> bool:
    return any(lane.allows(vclass) and lane.drivable for lane in edge.lanes) if vclass != "pedestrian" \
        else any(lane.allows("pedestrian") for lane in edge.lanes)


def write_routes(path: Path, net: SumoNet, types: list[VehicleType], duration: float, vehicle_period: float,
                 pedestrian_period: float, uturn_fraction: float, rng: np.random.Generator) -> dict[str, int]:
    """Poisson departures over ``duration`` s; returns trip counts per kind."""
    edges = net.normal_edges()
    vehicle_types_ = [t for t in types if t.vclass != "pedestrian"]
    weights = np.array([t.weight for t in vehicle_types_])
    weights = weights / weights.sum()
    sources = {t.id: [e for e in edges if _is_source(net, e) and _allows(e, t.vclass)] for t in vehicle_types_}
    sinks = {t.id: [e for e in edges if _is_sink(net, e) and _allows(e, t.vclass)] for t in vehicle_types_}
    interior = [e for e in edges if not _is_source(net, e) and not _is_sink(net, e)
                and net.reverse_edge(e) is not None and _allows(e, "passenger")]
    walkable = [e for e in edges if _allows(e, "pedestrian")]
    items: list[tuple[float, str]] = []
    counts = {"vehicles": 0, "uturn_trips": 0, "pedestrians": 0}
    t = float(rng.exponential(vehicle_period))
    while t < duration:
        vt = vehicle_types_[int(rng.choice(len(vehicle_types_), p=weights))]
        if sources[vt.id] and sinks[vt.id]:
            src = sources[vt.id][int(rng.integers(len(sources[vt.id])))]
            dst = sinks[vt.id][int(rng.integers(len(sinks[vt.id])))]
            via = ""
            if vt.vclass == "passenger" and interior and rng.random() < uturn_fraction:
                mid = interior[int(rng.integers(len(interior)))]
                via = f' via="{mid.id} {net.reverse_edge(mid).id}"'
                counts["uturn_trips"] += 1
            items.append((t, f'<trip id="v{counts["vehicles"]}" type="{vt.id}" depart="{t:.1f}" '
                             f'from="{src.id}" to="{dst.id}"{via} departLane="best" departSpeed="desired"/>'))
            counts["vehicles"] += 1
        t += float(rng.exponential(vehicle_period))
    t = float(rng.exponential(pedestrian_period))
    while t < duration and len(walkable) > 1:
        a, b = rng.choice(len(walkable), size=2, replace=False)
        items.append((t, f'<person id="p{counts["pedestrians"]}" type="{PEDESTRIAN_TYPE}" depart="{t:.1f}">'
                         f'<personTrip from="{walkable[a].id}" to="{walkable[b].id}"/></person>'))
        counts["pedestrians"] += 1
        t += float(rng.exponential(pedestrian_period))
    items.sort(key=lambda x: x[0])
    lines = ["<routes>"] + [_vtype_xml(vt) for vt in types] + [s for _, s in items] + ["</routes>"]
    path.write_text("\n".join(lines) + "\n")
    return counts


def _vtype_xml(vt: VehicleType) -> str:
    extra = ' lcMaxSpeedLatStanding="0"' if vt.vclass != "pedestrian" else ""
    return (f'<vType id={quoteattr(vt.id)} vClass="{vt.vclass}" length="{vt.length}" width="{vt.width}" '
            f'height="{vt.height}"{extra}/>')
