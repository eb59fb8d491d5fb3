"""Typed schema of the ``eval`` config group (conf/eval/*.yaml): a wrong key, type or value fails at start naming
``eval.<key>``."""

from __future__ import annotations

import builtins
import dataclasses
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from arma.evaluation.counterfactuals import CounterfactualRule
from arma.evaluation.decision_onset import OnsetRule
from arma.rollout.plan import SOURCES
from arma.rollout.sampling import SamplingConfig
from arma.utils.errors import UserError

EVAL_KINDS = ("decision", "realism", "intent", "decision_list")
PROTOCOLS = ("paper", "hold")  # decision: the target forced for inject_frames frames, or over the whole horizon
REALISM_CONFIGS = ("2024", "2025")


@dataclass(frozen=True)
class EvalConfig:
    """Every evaluation's keys; each kind reads the ones its yaml sets (the others keep their defaults)."""

    name: str
    split: str = "val"
    list: str | None = None  # decision / intent / decision_list: the benchmark list file
    max_per_class: int = 150  # decision_list
    limit_scenes: int | None = None  # scenes (spread evenly over the list or split); null = all
    num_rollouts: int = 10
    num_steps: int = 80
    batch_size: int = 1  # scenes per rollout batch
    inject_frames: int = 1  # decision / intent: frames the target is forced from the current one (then sampled)
    protocol: str = "paper"  # decision: paper (inject_frames, then the model's own) | hold (forced over the horizon)
    no_injection: bool = True  # decision: also sample each scene with no injection, same seed (the injection gain)
    inject_counterfactuals: bool = True  # decision: also inject the list's counterfactual targets (v2 lists)
    ego: str = "sampled"  # realism: meta-action source of the ego (sampled / log / foundation)
    others: str = "foundation"  # meta-action source of the other agents
    config: str = "2025"  # realism: sim-agents challenge config
    official_quirks: bool = True  # realism: match the official code's behaviour (false = the corrected variant)
    export: bool = False  # realism: also write the rollouts as a sim-agents submission
    submission: dict = field(default_factory=dict)  # realism export: SubmissionMetadata fields (account_name, ...)
    return_window: int = 30  # intent: frames after a maneuver ends within which keep lane must return
    viewer_scenes: builtins.list[str] = field(default_factory=builtins.list)  # decision: ids -> viewers/<id>.html
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    onset: OnsetRule = field(default_factory=OnsetRule)  # decision_list: the onset rule of maneuver targets
    counterfactual: CounterfactualRule = field(default_factory=CounterfactualRule)  # decision_list: the map search

    def __post_init__(self) -> None:
        if self.name not in EVAL_KINDS:
            raise UserError(f"eval.name={self.name!r}: must be one of {list(EVAL_KINDS)} (eval=<name>)")
        for key in ("max_per_class", "num_rollouts", "num_steps", "batch_size", "inject_frames", "return_window"):
            if getattr(self, key) < 1:
                raise UserError(f"eval.{key}={getattr(self, key)}: must be >= 1")
        if self.limit_scenes is not None and self.limit_scenes < 1:
            raise UserError(f"eval.limit_scenes={self.limit_scenes}: must be >= 1 or null")
        for key in ("ego", "others"):
            if getattr(self, key) not in SOURCES:
                raise UserError(f"eval.{key}={getattr(self, key)!r}: must be one of {list(SOURCES)}")
        if self.protocol not in PROTOCOLS:
            raise UserError(f"eval.protocol={self.protocol!r}: must be one of {list(PROTOCOLS)}")
        if self.config not in REALISM_CONFIGS:
            raise UserError(f"eval.config={self.config!r}: must be one of {list(REALISM_CONFIGS)}")
        if not all(isinstance(v, str) for v in self.viewer_scenes):
            raise UserError(f"eval.viewer_scenes={self.viewer_scenes!r}: expected a list of scenario ids")
        if self.viewer_scenes and self.name != "decision":
            raise UserError(f"eval.viewer_scenes: only eval=decision writes viewers (eval={self.name})")
        if self.name in ("decision", "intent", "decision_list") and not self.list:
            raise UserError(f"eval.list: eval={self.name} needs the benchmark list file")


def _type_ok(value: Any, hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, h) for h in typing.get_args(hint))
    if origin is list:
        return isinstance(value, list) and all(_type_ok(v, typing.get_args(hint)[0]) for v in value)
    if hint is type(None):
        return value is None
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


NESTED = {"onset": OnsetRule, "counterfactual": CounterfactualRule}  # eval.<key>: a mapping of that dataclass


def _nested(key: str, value: Any) -> Any:
    """The dataclass of ``eval.<key>`` from its mapping (unknown keys and wrong types fail naming the key)."""
    cls = NESTED[key]
    if not isinstance(value, Mapping):
        raise UserError(f"eval.{key}={value!r}: must be a mapping of {[f.name for f in dataclasses.fields(cls)]}")
    hints, names = typing.get_type_hints(cls), {f.name for f in dataclasses.fields(cls)}
    for name, item in value.items():
        if name not in names:
            raise UserError(f"eval.{key}.{name}: unknown key (keys: {sorted(names)})")
        if not _type_ok(item, hints[name]) or item < 0:
            raise UserError(f"eval.{key}.{name}={item!r}: expected a non-negative {hints[name]}")
    return cls(**{name: float(item) for name, item in value.items()})


def eval_config(values: Mapping[str, Any]) -> EvalConfig:
    """Validate a plain mapping of the ``eval`` group (unknown keys and wrong types fail naming the key)."""
    values = dict(values)
    hints = typing.get_type_hints(EvalConfig)
    names = {f.name for f in dataclasses.fields(EvalConfig)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise UserError(f"eval.{unknown[0]}: unknown key (keys: {sorted(names)})")
    sampling = values.pop("sampling", None)
    if sampling is not None and not isinstance(sampling, Mapping):
        raise UserError(f"eval.sampling={sampling!r}: must be a mapping of temperature, top_k, top_p")
    nested = {key: _nested(key, values.pop(key)) for key in NESTED if values.get(key) is not None}
    for key, value in values.items():
        if not _type_ok(value, hints[key]):
            raise UserError(f"eval.{key}={value!r}: expected {hints[key]}")
    try:
        parsed = SamplingConfig.from_mapping(sampling)
    except ValueError as err:
        raise UserError(f"eval.{err}") from None
    return EvalConfig(**values, **nested, sampling=parsed)
