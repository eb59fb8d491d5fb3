"""The typed ``pipeline.yaml`` config: model variants (how each is trained) and profiles (how big everything is)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from arma.utils.errors import UserError

EVAL_TASKS = ("decision", "realism", "intent")
REPLAYS = ("log", "momentum", "constant_velocity")  # evaluate.py's ckpt= values that need no checkpoint


@dataclass(frozen=True)
class Variant:
    """One model of the tables: the train.py overrides that make it and the variant it starts from, if any."""

    name: str
    train: tuple[str, ...]
    needs: str | None = None          # a variant whose last checkpoint becomes foundation_ckpt
    replay: str | None = None         # no training: evaluated as ckpt=<replay> (log, momentum, constant_velocity)


@dataclass(frozen=True)
class Profile:
    """Sizes of one chain: the data, the train.py overrides every run gets, per-variant extras, eval overrides."""

    name: str
    data: str
    prepare: tuple[str, ...]
    train: tuple[str, ...]
    variant_train: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    evaluate: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    needs: Mapping[str, str] = field(default_factory=dict)   # variant -> the variant it starts from here
    shared: tuple[str, ...] = ()      # variants trained once (seed 0) for every seed's cell
    checkpoints: Mapping[str, str] = field(default_factory=dict)  # variant -> its trained checkpoint (not trained)

    def train_seed(self, variant: str, seed: int) -> int:
        """The seed of the training a cell of ``seed`` uses for ``variant`` (0 for a shared variant)."""
        return 0 if variant in self.shared else seed

    def variants(self, variants: Mapping[str, Variant]) -> dict[str, Variant]:
        """The variants with this profile's ``needs`` in place of theirs."""
        return {n: Variant(n, v.train, self.needs.get(n, v.needs), v.replay) for n, v in variants.items()}

    def fixed_checkpoint(self, variant: str) -> str | None:
        """The checkpoint this profile evaluates for ``variant`` instead of training it, if any."""
        return self.checkpoints.get(variant)


def _strings(value: Any, key: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        raise UserError(f"{key}: expected a list of override strings, got {value!r}")
    return tuple(value)


def _mapping(value: Any, key: str) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise UserError(f"{key}: expected a mapping, got {value!r}")
    return value


def variants_from(raw: Mapping[str, Any]) -> dict[str, Variant]:
    """``variants`` of pipeline.yaml; an unknown key, a wrong type or a dangling ``needs`` fails naming the key."""
    out = {}
    for name, spec in _mapping(raw, "variants").items():
        spec = _mapping(spec, f"variants.{name}")
        unknown = set(spec) - {"train", "needs", "replay"}
        if unknown:
            raise UserError(f"variants.{name}.{sorted(unknown)[0]}: unknown key (known: train, needs, replay)")
        needs, replay = spec.get("needs"), spec.get("replay")
        if needs is not None and not isinstance(needs, str):
            raise UserError(f"variants.{name}.needs: expected a variant name, got {needs!r}")
        if replay is not None and (replay not in REPLAYS or spec.get("train") or needs):
            raise UserError(f"variants.{name}.replay={replay!r}: one of {list(REPLAYS)}, with no train or needs")
        out[name] = Variant(name, _strings(spec.get("train"), f"variants.{name}.train"), needs, replay)
    for v in out.values():
        if v.needs is not None and v.needs not in out:
            raise UserError(f"variants.{v.name}.needs={v.needs!r}: no such variant (known: {sorted(out)})")
    return out


def profile_from(raw: Mapping[str, Any], variants: Mapping[str, Variant]) -> Profile:
    """``profile`` of pipeline.yaml, checked against the variants and the evaluation tasks."""
    raw = _mapping(raw, "profile")
    known = {"name", "data", "prepare", "train", "variant_train", "evaluate", "needs", "shared", "checkpoints"}
    unknown = set(raw) - known
    if unknown:
        raise UserError(f"profile.{sorted(unknown)[0]}: unknown key (known: {sorted(known)})")
    for key in ("name", "data"):
        if not isinstance(raw.get(key), str) or not raw.get(key):
            raise UserError(f"profile.{key}: expected a non-empty string, got {raw.get(key)!r}")
    variant_train = {}
    for name, overrides in _mapping(raw.get("variant_train"), "profile.variant_train").items():
        if name not in variants:
            raise UserError(f"profile.variant_train.{name}: no such variant (known: {sorted(variants)})")
        variant_train[name] = _strings(overrides, f"profile.variant_train.{name}")
    evaluate = {}
    for task, overrides in _mapping(raw.get("evaluate"), "profile.evaluate").items():
        if task not in EVAL_TASKS:
            raise UserError(f"profile.evaluate.{task}: no such evaluation (known: {list(EVAL_TASKS)})")
        evaluate[task] = _strings(overrides, f"profile.evaluate.{task}")
    needs = {}
    for name, start in _mapping(raw.get("needs"), "profile.needs").items():
        if name not in variants or start not in variants:
            raise UserError(f"profile.needs.{name}={start!r}: no such variant (known: {sorted(variants)})")
        needs[name] = start
    shared = _strings(raw.get("shared"), "profile.shared")
    for name in shared:
        if name not in variants:
            raise UserError(f"profile.shared: {name!r} is no variant (known: {sorted(variants)})")
    checkpoints = {}
    for name, path in _mapping(raw.get("checkpoints"), "profile.checkpoints").items():
        if name not in variants or not isinstance(path, str) or not path:
            raise UserError(f"profile.checkpoints.{name}={path!r}: a variant (known: {sorted(variants)}) and the path "
                            "of its trained checkpoint")
        checkpoints[name] = path
    return Profile(raw["name"], raw["data"], _strings(raw.get("prepare"), "profile.prepare"),
                   _strings(raw.get("train"), "profile.train"), variant_train, evaluate, needs, shared, checkpoints)
