"""Check plain config values against type hints: dataclasses, TypedDicts, ``_target_`` nodes and builtin types.

:func:`check_value` returns one message per problem, each starting with the full key (``trainer.max_epochs='abc':
expected int``, ``data.sim.foo: unknown key``). A schema is a dataclass (its fields with defaults are optional) or a
TypedDict (``NotRequired`` keys are optional); unknown keys are always errors. A :class:`Target` node is checked
against the signature of the class or function its ``_target_`` names: unknown keyword arguments (unless it takes
``**kwargs``) and values of a wrong builtin type fail. ``"???"`` (a value still to be given) passes: OmegaConf
fails naming the key where it is read.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import PurePath
from typing import Any, Literal, NotRequired, Required, Union

from hydra.utils import get_object

from arma.utils.errors import UserError

MISSING_VALUE = "???"
HYDRA_KEYS = frozenset({"_target_", "_partial_", "_convert_", "_recursive_", "_args_"})
_UNIONS = (Union, types.UnionType)
_SEQUENCES = (list, tuple, Sequence)
_MAPPINGS = (dict, Mapping)


class ConfigError(UserError):
    """A composed config that does not fit its schema; one line per problem, each starting with the full key."""


class Target:
    """Hint of a Hydra ``_target_`` node: its keyword arguments are checked against the target's signature."""


class Derived:
    """``Annotated[Schema, Derived("d_a")]``: keys the YAML leaves null, filled at start from other groups."""

    def __init__(self, *keys: str) -> None:
        self.keys = keys


def join(key: str, name: str) -> str:
    """``key.name`` (just ``name`` at the root)."""
    return f"{key}.{name}" if key else name


def describe(hint: Any) -> str:
    """A short human name of a type hint (``int | None``, ``one of ['step', 'epoch']``, ``list of str``)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in _UNIONS:
        return " | ".join(describe(a) for a in args)
    if origin is Literal:
        return f"one of {list(args)}"
    if origin in _SEQUENCES:
        return f"list of {describe(args[0])}" if args else "list"
    if origin in _MAPPINGS:
        return "mapping"
    if hint is type(None):
        return "null"
    if hint is Target:
        return "a mapping with _target_"
    if _is_schema(hint):
        return f"mapping ({hint.__name__})"
    return getattr(hint, "__name__", str(hint))


def _is_schema(hint: Any) -> bool:
    return isinstance(hint, type) and (dataclasses.is_dataclass(hint) or typing.is_typeddict(hint))


def schema_fields(schema: type) -> tuple[dict[str, Any], set[str]]:
    """(hint per key, required keys) of a dataclass or TypedDict schema."""
    hints = typing.get_type_hints(schema, include_extras=True)
    if typing.is_typeddict(schema):
        return {k: _strip_required(h) for k, h in hints.items()}, set(schema.__required_keys__)
    fields = dataclasses.fields(schema)
    required = {f.name for f in fields if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    return {f.name: hints[f.name] for f in fields}, required


def _strip_required(hint: Any) -> Any:
    return typing.get_args(hint)[0] if typing.get_origin(hint) in (Required, NotRequired) else hint


def check_value(value: Any, hint: Any, key: str) -> list[str]:
    """Problems of ``value`` (plain containers, resolved) against ``hint``; [] when it fits."""
    if value == MISSING_VALUE or hint is Any:
        return []
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Annotated:
        derived = {k for meta in args[1:] if isinstance(meta, Derived) for k in meta.keys}
        return _check_fields(value, args[0], key, derived)
    if hint is Target:
        return check_target(value, key)
    if _is_schema(hint):
        return _check_fields(value, hint, key, set())
    if origin in _UNIONS:
        return _check_union(value, args, key)
    if origin is Literal:
        return [] if any(value == a and type(value) is type(a) for a in args) else \
            [f"{key}={value!r}: must be one of {list(args)}"]
    if origin in _SEQUENCES or hint in _SEQUENCES:
        return _check_sequence(value, hint, key)
    if origin in _MAPPINGS or hint in _MAPPINGS:
        if not isinstance(value, Mapping):
            return [f"{key}={value!r}: expected a mapping"]
        item = args[1] if len(args) == 2 else Any
        return [e for k, v in value.items() for e in check_value(v, item, join(key, str(k)))]
    return [] if _scalar_ok(value, hint) else [f"{key}={value!r}: expected {describe(hint)}"]


def _scalar_ok(value: Any, hint: Any) -> bool:
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if isinstance(hint, type) and issubclass(hint, PurePath | os.PathLike):
        return isinstance(value, str)
    return isinstance(value, hint)


def _check_fields(value: Any, schema: type, key: str, nullable: set[str]) -> list[str]:
    if not isinstance(value, Mapping):
        return [f"{key}={value!r}: expected {describe(schema)}"]
    hints, required = schema_fields(schema)
    errors = [f"{join(key, str(k))}: unknown key (known: {sorted(hints)})" for k in value if k not in hints]
    errors += [f"{join(key, k)}: missing (required by {schema.__name__})" for k in sorted(required - set(value))]
    for name, item in value.items():
        if name in hints and not (name in nullable and item is None):
            errors += check_value(item, hints[name], join(key, name))
    return errors


def _check_union(value: Any, arms: tuple[Any, ...], key: str) -> list[str]:
    outcomes = [check_value(value, arm, key) for arm in arms]
    if any(not errors for errors in outcomes):
        return []
    shaped = [(arm, errors) for arm, errors in zip(arms, outcomes, strict=True) if _shape(arm) == _shape(value)]
    if len(shaped) == 1:  # the one arm of the value's shape explains best (data.sim.duration, not data)
        return shaped[0][1]
    discriminators = _discriminators(tuple(arm for arm, _ in shaped))
    if isinstance(value, Mapping) and discriminators:  # several schemas told apart by a Literal key (data.source)
        for name, allowed in discriminators.items():
            if value.get(name) not in allowed:
                return [f"{join(key, name)}={value.get(name)!r}: must be one of {allowed}"]
        claimed = [errors for arm, errors in shaped
                   if all(value.get(name) in _literal_keys(arm)[name] for name in discriminators)]
        if len(claimed) == 1:
            return claimed[0]
    return [f"{key}={value!r}: expected {' | '.join(describe(a) for a in arms)}"]


def _shape(hint_or_value: Any) -> str:
    """"mapping", "list" or "scalar", of a hint or of a value."""
    hint = hint_or_value
    origin = typing.get_origin(hint)
    if isinstance(hint, Mapping) or hint is Target or _is_schema(hint) or origin is typing.Annotated \
            or origin in _MAPPINGS or hint in _MAPPINGS:
        return "mapping"
    if isinstance(hint, list | tuple) or origin in _SEQUENCES or hint in _SEQUENCES:
        return "list"
    return "scalar"


def _literal_keys(schema: Any) -> dict[str, tuple[Any, ...]]:
    if not _is_schema(schema):
        return {}
    return {k: typing.get_args(h) for k, h in schema_fields(schema)[0].items() if typing.get_origin(h) is Literal}


def _discriminators(arms: tuple[Any, ...]) -> dict[str, list[Any]]:
    """Literal keys every arm (all schemas) has, with all their allowed values."""
    if len(arms) < 2 or not all(_is_schema(a) for a in arms):
        return {}
    keyed = [_literal_keys(a) for a in arms]
    common = set.intersection(*(set(k) for k in keyed))
    return {name: [v for k in keyed for v in k[name]] for name in sorted(common)}


def _check_sequence(value: Any, hint: Any, key: str) -> list[str]:
    if not isinstance(value, list | tuple):
        return [f"{key}={value!r}: expected {describe(hint)}"]
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and args and args[-1] is not Ellipsis:
        if len(value) != len(args):
            return [f"{key}={list(value)!r}: expected {len(args)} values"]
        return [e for i, (v, h) in enumerate(zip(value, args, strict=True)) for e in check_value(v, h, f"{key}[{i}]")]
    item = args[0] if args else Any
    return [e for i, v in enumerate(value) for e in check_value(v, item, f"{key}[{i}]")]


def check_target(value: Any, key: str) -> list[str]:
    """Problems of a ``_target_`` node: an unimportable target, keyword arguments its signature lacks, values of a
    wrong builtin type, required arguments left out (unless ``_partial_``)."""
    if not isinstance(value, Mapping) or not isinstance(value.get("_target_"), str):
        return [f"{key}={value!r}: expected a mapping with a _target_ (the class or function to build)"]
    try:
        target = get_object(value["_target_"])
    except Exception as err:  # whatever the import raises: reported with the key
        return [f"{join(key, '_target_')}={value['_target_']!r}: cannot be imported ({err})"]
    params, hints, open_kwargs = _signature(target)
    name = getattr(target, "__name__", value["_target_"])
    errors = []
    for arg, item in value.items():
        sub = join(key, str(arg))
        if arg in HYDRA_KEYS:
            continue
        if arg not in params:
            if not open_kwargs:
                errors.append(f"{sub}: unknown key ({name} takes {sorted(params)})")
        elif isinstance(item, Mapping) and "_target_" in item:
            errors += check_target(item, sub)
        elif _checkable(hints.get(arg)):
            errors += check_value(item, hints[arg], sub)
    if not value.get("_partial_"):
        errors += [f"{join(key, p)}: missing ({name} requires it)" for p, param in params.items()
                   if param.default is inspect.Parameter.empty and p not in value]
    return errors


def _signature(target: Any) -> tuple[dict[str, inspect.Parameter], dict[str, Any], bool]:
    """(keyword parameters, their hints, whether it takes ``**kwargs``); a class forwarding ``*args, **kwargs``
    to its base is read through the first base in its MRO that names its parameters."""
    candidates = [target] if not isinstance(target, type) else list(target.__mro__[:-1])
    for candidate in candidates:
        try:
            signature = inspect.signature(candidate)
        except (TypeError, ValueError):
            continue
        params = list(signature.parameters.values())
        if params and all(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in params) and candidate is not \
                candidates[-1]:
            continue
        named = {p.name: p for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
        function = candidate.__init__ if isinstance(candidate, type) else candidate
        try:
            hints = typing.get_type_hints(function)
        except Exception:  # an annotation that does not resolve (a forward reference): keep those that are objects
            hints = {p.name: p.annotation for p in params if not isinstance(p.annotation, str)}
        return named, hints, any(p.kind is p.VAR_KEYWORD for p in params)
    return {}, {}, True


def _checkable(hint: Any) -> bool:
    """Whether a signature's hint is made of types a config value can be checked against."""
    if hint is None:
        return False
    if hint in (int, float, bool, str, type(None), Any, list, tuple, dict) or (
            isinstance(hint, type) and issubclass(hint, PurePath)):
        return True
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Literal:
        return True
    if origin in _UNIONS or origin in _SEQUENCES or origin in _MAPPINGS:
        return all(a is Ellipsis or _checkable(a) for a in args)
    return False
