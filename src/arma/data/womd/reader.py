"""``read_scenarios``: WOMD Scenario TFRecord file -> validated :class:`Scene` per record.

Every record becomes a Scene that passed ``Scene.validate`` and has at least one road
edge (the official sim-agents metrics refuse scenes without), or a :class:`RecordError`
naming the file, the record index, the field and the reason: raised with
``on_error="raise"``, recorded in the :class:`ReadReport` and skipped with ``"skip"``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from google.protobuf.message import DecodeError

from arma.data.codes import is_road_edge
from arma.data.scene import Scene, SceneError
from arma.data.womd.from_proto import (
    DANGLING_FIELDS,
    REQUIRED_FIELDS,
    ConversionError,
    Converted,
    scenario_to_scene,
)
from arma.data.womd.proto import scenario_pb2
from arma.data.womd.tfrecord import RecordError, iter_records
from arma.utils.errors import UserError

ON_ERROR = ("raise", "skip")
# Scenario ids become file names of prepared shards.
_SAFE_ID = re.compile(r"[A-Za-z0-9_.-]+")


@dataclass
class ReadReport:
    """Counts of one or more reads: records seen, scenes converted, records refused, references dropped."""

    records: int = 0
    converted: int = 0
    refused: list[dict[str, Any]] = field(default_factory=list)
    dangling: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DANGLING_FIELDS, 0))

    def refuse(self, err: RecordError) -> None:
        self.records += 1
        self.refused.append(err.to_dict())

    def accept(self, converted: Converted) -> None:
        self.records += 1
        self.converted += 1
        for name, count in converted.dangling.items():
            self.dangling[name] = self.dangling.get(name, 0) + count

    def to_dict(self) -> dict[str, Any]:
        return {"records": self.records, "converted": self.converted, "refused": len(self.refused),
                "refused_records": list(self.refused), "dangling": dict(self.dangling)}


def read_scenarios(path: str | os.PathLike, on_error: str = "raise",
                   report: ReadReport | None = None) -> Iterator[Scene]:
    """Yield the Scenes of a Scenario TFRecord file (plain or gzip), in record order.

    ``report``, when given, accumulates the counts (refused records listed with their reason).
    """
    if on_error not in ON_ERROR:
        raise ValueError(f"on_error={on_error!r} is not one of {ON_ERROR}")
    report = report if report is not None else ReadReport()
    handler = report.refuse if on_error == "skip" else None
    for index, data in iter_records(path, on_error=handler):
        try:
            converted = record_to_scene(path, index, data)
        except RecordError as err:
            if handler is None:
                raise
            handler(err)
            continue
        report.accept(converted)
        yield converted.scene


def check_scenario_file(path: str | os.PathLike) -> scenario_pb2.Scenario:
    """The first Scenario of ``path``; raises :class:`UserError` naming the file unless that record is framed as a
    TFRecord and parses as a Scenario with its required fields (a cheap check at start; the records are checked one
    by one when converted)."""
    try:
        with closing(iter_records(path)) as records:
            first = next(records, None)
        if first is None:
            raise RecordError(path, 0, "no record (empty file)")
        proto = parse_scenario(path, *first)
        missing = [name for name in REQUIRED_FIELDS if not proto.HasField(name)]
        if missing or not proto.timestamps_seconds:
            raise RecordError(path, 0, f"no {(missing or ['timestamps_seconds'])[0]} (not a Scenario?)")
        return proto
    except RecordError as err:
        raise UserError(f"{path}: not a Scenario TFRecord file ({err.reason})") from None
    except OSError as err:
        raise UserError(f"{path}: cannot be read ({err})") from None


def parse_scenario(path: str | os.PathLike, index: int, data: bytes) -> scenario_pb2.Scenario:
    """Decode one record as a Scenario proto."""
    if not data:
        raise RecordError(path, index, "zero-length record (valid framing, but not a Scenario)")
    try:
        return scenario_pb2.Scenario.FromString(data)
    except DecodeError as err:
        raise RecordError(path, index, f"not a Scenario proto ({err})") from err


def record_to_scene(path: str | os.PathLike, index: int, data: bytes) -> Converted:
    """Decode, convert and check one record."""
    proto = parse_scenario(path, index, data)
    sid = proto.scenario_id
    try:
        converted = scenario_to_scene(proto)
    except ConversionError as err:
        raise RecordError(path, index, f"scene {sid!r}: {err.reason}", field=err.field) from err
    scene = converted.scene
    try:
        scene.validate(source=f"{Path(path)}[{index}]")
    except SceneError as err:
        raise RecordError(path, index, f"scene {sid!r}: {err.reason}", field=err.field) from err
    if not _SAFE_ID.fullmatch(sid):
        raise RecordError(path, index, f"scene {sid!r}: id is not made of [A-Za-z0-9_.-]",
                          field="scenario_id")
    if not is_road_edge(scene.map_type).any():
        raise RecordError(path, index, f"scene {sid!r}: no road edge (the official sim-agents metrics "
                                       "refuse such scenes)", field="map_features")
    return converted
