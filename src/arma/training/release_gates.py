"""Quality gates of the release models, judged on a model card's figures: its last validation (``val``) and its
benchmark rows (evaluate.py metrics.json files, each with the evaluation's identity).

A gate names a metric of one row, a comparison and a bound; a relative gate adds the same metric of another row
to the bound (the foundation's off-road rate is bounded by the logged futures' own + 0.05). A gate whose row or
metric is missing, or whose row was not evaluated the way the gate needs (``requires``: identity keys), is *not
measured*: a card never reads as passing on figures it lacks.
"""

from __future__ import annotations

import operator
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from arma.labels.meta_action import META_ACTION_NAMES, MetaAction

VAL = "val"
DECISION = "decision"  # the model's decision-following evaluation on the v2 list (the control benchmark)
LOG = "log"  # the same evaluation of ckpt=log: the logged futures on the same scenes
PAPER_PROTOCOL = {"eval.name": "decision", "eval.protocol": "paper", "eval.inject_frames": 1}
_OPS = {">=": operator.ge, "<=": operator.le}
_MANEUVERS = tuple(META_ACTION_NAMES[c] for c in (MetaAction.LEFT_LANE_CHANGE, MetaAction.RIGHT_LANE_CHANGE,
                                                   MetaAction.TURN_LEFT, MetaAction.TURN_RIGHT))


@dataclass(frozen=True)
class Gate:
    """``metric`` of ``row`` ``op`` ``bound`` (+ the same metric of ``relative_to``)."""

    metric: str
    row: str
    op: str
    bound: float
    relative_to: str | None = None
    requires: Mapping[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        bound = f"{self.relative_to}'s + {self.bound:g}" if self.relative_to else f"{self.bound:g}"
        return f"{self.row} {self.metric} {self.op} {bound}"


GATES: dict[str, tuple[Gate, ...]] = {
    "foundation": (
        Gate("val/token_acc", VAL, ">=", 0.55),
        Gate("collision_rate", DECISION, "<=", 0.10, requires={"eval.name": "decision"}),
        Gate("offroad_rate", DECISION, "<=", 0.05, relative_to=LOG, requires={"eval.name": "decision"}),
    ),
    "meta": (
        *(Gate(f"sample_follow_rate/{c}", DECISION, ">=", 0.8, requires=PAPER_PROTOCOL) for c in _MANEUVERS),
        *(Gate(f"injection_gain/{c}", DECISION, ">=", 0.5, requires=PAPER_PROTOCOL) for c in _MANEUVERS),
        Gate("counterfactual/sample_follow_rate", DECISION, ">=", 0.6, requires=PAPER_PROTOCOL),
        Gate("map", DECISION, ">=", 0.6, requires=PAPER_PROTOCOL),
    ),
}


def _figure(rows: Mapping[str, Mapping[str, Any]], row: str, metric: str,
            requires: Mapping[str, Any]) -> tuple[float | None, str | None]:
    """(value, None), or (None, why it is not measured)."""
    if row not in rows:
        return None, f"no {row!r} row on the card"
    found = rows[row]
    identity = found.get("eval") or {}
    for key, want in requires.items():
        if identity.get(key) != want:
            return None, f"row {row!r} has {key}={identity.get(key)!r}, the gate needs {want!r}"
    value = found.get("metrics", {}).get(metric)
    if value is None:
        return None, f"row {row!r} has no {metric!r}"
    return float(value), None


def judge_gates(name: str, val: Mapping[str, float], benchmarks: Mapping[str, Mapping[str, Any]]) -> list[dict]:
    """Each gate of release ``name`` (none for a name without gates) judged on the card's figures: its text,
    value, the bound it is held to, and ``met`` (true / false, or null with ``why`` where not measured)."""
    rows = {VAL: {"metrics": dict(val), "eval": {}}, **benchmarks}
    verdicts = []
    for gate in GATES.get(name, ()):
        value, why = _figure(rows, gate.row, gate.metric, gate.requires)
        bound: float | None = gate.bound
        if why is None and gate.relative_to is not None:
            reference, why = _figure(rows, gate.relative_to, gate.metric, {})
            bound = None if reference is None else reference + gate.bound
        verdict = {"gate": str(gate), "value": value, "bound": bound,
                   "met": None if why else bool(_OPS[gate.op](value, bound))}
        if why:
            verdict["why"] = why
        verdicts.append(verdict)
    return verdicts


def gates_met(verdicts: list[dict]) -> bool | None:
    """True when every gate is met, False when one is not, None when none fails but one is not measured."""
    if any(v["met"] is False for v in verdicts):
        return False
    return None if any(v["met"] is None for v in verdicts) else True
