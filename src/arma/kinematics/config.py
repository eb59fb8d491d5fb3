"""Typed configuration of the CTRA action tokens (mirrors ``conf/tokens/ctra.yaml``).

The dataclass defaults are the named defaults; the YAML file repeats them for
Hydra (a test keeps the two equal). :func:`tokens_config` builds the typed
object from a Hydra/OmegaConf node or any mapping, filling missing keys.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from omegaconf import OmegaConf

from arma.data.codes import AgentType
from arma.data.scene import DT


@dataclass(frozen=True)
class VocabConfig:
    """Joint acceleration × yaw-rate grid; ``power`` > 1 makes bins denser near zero."""

    n_acc: int = 25
    n_yaw: int = 33
    acc_range: tuple[float, float] = (-6.0, 6.0)  # m/s²
    yaw_range: tuple[float, float] = (-1.6, 1.6)  # rad/s
    acc_power: float = 1.5
    yaw_power: float = 2.0


@dataclass(frozen=True)
class InferenceConfig:
    """Rolling-horizon fit of App. B.4: horizon, Gauss-Newton settings, residual weights."""

    horizon: int = 3  # k, frames fitted at every step
    iterations: int = 1  # Gauss-Newton iterations per frame (warm-started)
    damping: float = 1.0e-6  # Levenberg-Marquardt diagonal
    position_weight: float = 10.0  # 1/m
    heading_weight: float = 5.0  # 1/rad
    speed_weight: float = 2.0  # s/m
    acc_reg: float = 0.02  # s²/m, pulls accelerations to 0
    yaw_reg: float = 0.02  # s/rad, pulls yaw rates to 0
    acc_smooth: float = 0.02  # penalty on changes of acceleration within the horizon
    yaw_smooth: float = 0.02  # penalty on changes of yaw rate within the horizon
    displacement_types: tuple[int, ...] = (int(AgentType.PEDESTRIAN), int(AgentType.CYCLIST))
    displacement_half_window: int = 4  # frames each side of the smoothed displacement velocity
    min_speed: float = 0.5  # m/s; slower displacement gives no heading (the last one is held)


@dataclass(frozen=True)
class TokensConfig:
    """The ``tokens`` config group: frame period, vocabulary, inference."""

    dt: float = DT  # s
    vocab: VocabConfig = field(default_factory=VocabConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)


def _as_dict(node: Mapping[str, Any] | Any) -> dict[str, Any]:
    """A plain dict from a mapping or an OmegaConf node."""
    if OmegaConf.is_config(node):
        return dict(OmegaConf.to_container(node, resolve=True))  # type: ignore[arg-type]
    return dict(node)


def _build(cls: type, node: Any) -> Any:
    """Dataclass ``cls`` from ``node``, converting lists to tuples and rejecting unknown keys."""
    values = _as_dict(node) if node is not None else {}
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise KeyError(f"{cls.__name__}: unknown keys {unknown}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def tokens_config(cfg: TokensConfig | Mapping[str, Any] | Any | None = None) -> TokensConfig:
    """Typed tokens config from ``cfg`` (a TokensConfig, a mapping, a DictConfig or None for defaults)."""
    if isinstance(cfg, TokensConfig):
        return cfg
    values = _as_dict(cfg) if cfg is not None else {}
    unknown = sorted(set(values) - {"dt", "vocab", "inference"})
    if unknown:
        raise KeyError(f"TokensConfig: unknown keys {unknown}")
    return TokensConfig(dt=float(values.get("dt", DT)),
                        vocab=_build(VocabConfig, values.get("vocab")),
                        inference=_build(InferenceConfig, values.get("inference")))
