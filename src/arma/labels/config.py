"""Labeler thresholds: dataclasses whose defaults mirror ``conf/labels/default.yaml``."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar


@dataclass(frozen=True)
class MatchingConfig:
    """Lane matching (candidate search and Viterbi costs)."""

    spacing: float = 2.0
    k: int = 12
    max_distance: float = 4.0
    max_heading_deg: float = 60.0
    max_candidates: int = 5
    sigma_d: float = 1.0
    sigma_heading_deg: float = 20.0
    off_lane_cost: float = 16.0
    off_lane_switch_cost: float = 4.0
    cost_successor: float = 0.5
    cost_neighbour: float = 4.0
    cost_successor2: float = 1.5
    cost_diagonal: float = 5.0
    cost_sibling: float = 6.0
    cost_predecessor: float = 8.0
    cost_jump: float = 12.0
    lane_types: tuple[int, ...] = (0, 1, 2)


@dataclass(frozen=True)
class LongIntervalConfig:
    """One label per agent over a fixed future interval (baselines)."""

    start: int = 11
    end: int = 90
    rule: str = "first_maneuver"
    stationary_fraction: float = 0.5


@dataclass(frozen=True)
class ValidationConfig:
    """Ground truth from SUMO extras and event matching."""

    gt_stationary_speed: float = 0.3
    gt_partial_turn: str = "angle"
    gt_turn_deg: tuple[float, float] = (30.0, 45.0)
    gt_uturn_min_deg: float = 90.0
    gt_reversal_deg: float = 165.0
    gt_lc_event_half_frames: int = 15
    gt_min_boundary_frames: int = 10
    gt_ignore_unfinished_turns: bool = True
    gt_ignore_lc_pieces: bool = True
    min_overlap_frames: int = 1
    bridge_stationary: bool = True


@dataclass(frozen=True)
class LabelConfig:
    """Frame-level labeler thresholds (paper App. C); see the yaml for each key's meaning."""

    window_half: int = 5
    eps_v: float = 0.3
    eps_s: float = 0.03
    eps_kappa: float = 0.015
    eps_d: float = 0.3
    d_min: float = 1.75
    kappa_min: float = 0.015
    kappa_max: float = 0.25
    theta_min_deg: float = 35.0
    alpha_deg: float = 45.0
    curvature_from: str = "heading"
    min_curvature_speed: float = 1.0
    turn_gap_frames: int = 3
    turn_merge_gap_m: float = 10.0
    uturn_cut_min_deg: float = 90.0
    uturn_lane_alpha_deg: float = 15.0
    lc_lat_speed: float = 0.15
    lc_max_half_frames: int = 40
    lc_min_lane_gap: float = 2.0
    lc_max_lane_angle_deg: float = 30.0
    lc_cut_shift_fraction: float = 0.5
    min_duration_frames: int = 5
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    long_interval: LongIntervalConfig = field(default_factory=LongIntervalConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)


_T = TypeVar("_T")


def _build(cls: type[_T], values: Mapping[str, Any], where: str) -> _T:
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise KeyError(f"unknown labels config key(s) {', '.join(where + k for k in unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        default = getattr(cls(), name)
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, f"{where}{name}.")
        elif isinstance(default, tuple):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = type(default)(value)
    return cls(**kwargs)


def label_config(cfg: LabelConfig | Mapping[str, Any] | None = None) -> LabelConfig:
    """A :class:`LabelConfig` from ``None`` (defaults), a mapping or DictConfig (the yaml), or itself."""
    if cfg is None:
        return LabelConfig()
    if isinstance(cfg, LabelConfig):
        return cfg
    if not isinstance(cfg, Mapping):
        raise TypeError(f"labels config must be a mapping or LabelConfig, got {type(cfg).__name__}")
    return _build(LabelConfig, cfg, "labels.")
