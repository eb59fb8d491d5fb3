"""The Sim Agents Challenge metric configurations (2024 and 2025), as our own data.

Values transcribed from the official ``challenge_2024_config.textproto`` and
``challenge_2025_sim_agents_config.textproto`` (waymo-open-dataset 1.6.7). The two
differ only in two weights: distance to road edge (0.10 in 2024, 0.05 in 2025) and
traffic-light violation (0.00 in 2024, 0.05 in 2025). Official numbers are float32
protos; the pseudocounts below are those float32 values, widened exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

# The BernoulliEstimate default pseudocount (the configs leave it unset), float32 0.001.
BERNOULLI_PSEUDOCOUNT = float(np.float32(0.001))

# Metric names (without the ``_likelihood`` suffix) per leaderboard bucket, in the official order.
BUCKETS: dict[str, tuple[str, ...]] = {
    "kinematic_metrics": ("linear_speed", "linear_acceleration", "angular_speed", "angular_acceleration"),
    "interactive_metrics": ("distance_to_nearest_object", "collision_indication", "time_to_collision"),
    "map_based_metrics": ("distance_to_road_edge", "offroad_indication", "traffic_light_violation"),
}
METRIC_NAMES: tuple[str, ...] = tuple(name for names in BUCKETS.values() for name in names)


@dataclass(frozen=True)
class FeatureConfig:
    """How one feature is scored: a histogram over [min_val, max_val] or a Bernoulli, and its weight."""

    weight: float
    num_bins: int = 0  # 0: Bernoulli estimate
    min_val: float = 0.0
    max_val: float = 0.0
    pseudocount: float = BERNOULLI_PSEUDOCOUNT

    @property
    def is_bernoulli(self) -> bool:
        return self.num_bins == 0


@dataclass(frozen=True)
class MetricsConfig:
    """One challenge year's configuration: a FeatureConfig per metric name of METRIC_NAMES."""

    name: str
    features: dict[str, FeatureConfig]

    def __getitem__(self, metric: str) -> FeatureConfig:
        return self.features[metric]

    def weight(self, metric: str) -> float:
        return self.features[metric].weight


def _f32(value: float) -> float:
    return float(np.float32(value))


def _histogram(weight: float, lo: float, hi: float, bins: int) -> FeatureConfig:
    return FeatureConfig(weight=_f32(weight), num_bins=bins, min_val=_f32(lo), max_val=_f32(hi), pseudocount=_f32(0.1))


def _config(name: str, road_edge_weight: float, traffic_light_weight: float) -> MetricsConfig:
    # Every histogram feature of both configs treats time steps as independent samples.
    return MetricsConfig(name, {
        "linear_speed": _histogram(0.05, 0.0, 25.0, 10),
        "linear_acceleration": _histogram(0.05, -12.0, 12.0, 11),
        "angular_speed": _histogram(0.05, -0.628, 0.628, 11),
        "angular_acceleration": _histogram(0.05, -3.14, 3.14, 11),
        "distance_to_nearest_object": _histogram(0.1, -5.0, 40.0, 10),
        "collision_indication": FeatureConfig(weight=_f32(0.25)),
        "time_to_collision": _histogram(0.1, 0.0, 5.0, 10),
        "distance_to_road_edge": _histogram(road_edge_weight, -20.0, 40.0, 10),
        "offroad_indication": FeatureConfig(weight=_f32(0.25)),
        "traffic_light_violation": FeatureConfig(weight=_f32(traffic_light_weight)),
    })


CONFIGS: dict[str, MetricsConfig] = {
    "2024": _config("2024", road_edge_weight=0.1, traffic_light_weight=0.0),
    "2025": _config("2025", road_edge_weight=0.05, traffic_light_weight=0.05),
}


def get_config(config: str | MetricsConfig) -> MetricsConfig:
    """The config of a challenge year ("2024", "2025") or a MetricsConfig passed through."""
    if isinstance(config, MetricsConfig):
        return config
    if config not in CONFIGS:
        raise ValueError(f"unknown realism config {config!r}; known: {sorted(CONFIGS)}")
    return CONFIGS[config]


@dataclass(frozen=True)
class Quirks:
    """Official behaviours kept by default (True); each False is the corrected variant.

    Corrected: NaN samples are left out of the histograms; ADE averages over the log-valid future
    steps only; speed/acceleration validity uses the history (step 11 needs steps 10 and 12);
    the nearest lane is the one at the smallest true distance; the violation rate counts vehicles
    only, like the likelihood. Box sizes come from the current step in both variants (a rollout
    has no others).
    """

    nan_in_last_bin: bool = True  # NaN padding of simulated kinematics counts in the last histogram bin
    ade_over_history: bool = True  # ADE averages over every log-valid step of the 91, history included
    kinematic_validity_after_slicing: bool = True  # first future step dropped from speed validity (2 from accel.)
    lane_search_bug: bool = True  # traffic lights: mis-signed segment distance + zero-padding segment
    red_light_rate_all_types: bool = True  # the violation rate counts every type (the likelihood only vehicles)

    @classmethod
    def of(cls, official_quirks: bool | Quirks) -> Quirks:
        """All official (True), all corrected (False), or the given Quirks."""
        if isinstance(official_quirks, Quirks):
            return official_quirks
        return cls() if official_quirks else cls(**{f.name: False for f in fields(cls)})
