"""The Waymo Sim Agents realism metrics (2024 / 2025 challenge configs) in torch, agreeing with the official code.

``score_scenario(scene, object_id, x, y, z, heading, config="2025")`` returns the official
per-scenario fields (``metametric``, every ``*_likelihood``, ADE / minADE, the simulated rates)
and the leaderboard buckets (``realism_meta_metric``, ``kinematic_metrics``,
``interactive_metrics``, ``map_based_metrics``, ``min_ade``); ``aggregate`` combines scenarios as
the official does (a plain mean of every field; the buckets, being linear, follow).

The official code's quirks are reproduced unless ``official_quirks=False`` (or a :class:`Quirks`
with some switched off). Precision: kinematic features are computed in float32 exactly as the
official does (bit for bit); geometric features in float64 and rounded to float32 before
binning. A geometric value within float32 rounding of a histogram edge (on WOMD coordinates,
~1e-4 m) can fall in the neighbouring bin, which moves a likelihood by ~1e-4 — the official's
own float32 arithmetic is no more exact there.
"""

from arma.metrics.realism.config import CONFIGS, FeatureConfig, MetricsConfig, Quirks, get_config
from arma.metrics.realism.inputs import evaluated_object_ids, simulated_object_ids
from arma.metrics.realism.score import (
    Features,
    aggregate,
    buckets,
    compute_features,
    score_features,
    score_scenario,
)

__all__ = [
    "CONFIGS", "FeatureConfig", "Features", "MetricsConfig", "Quirks", "aggregate", "buckets", "compute_features",
    "evaluated_object_ids", "get_config", "score_features", "score_scenario", "simulated_object_ids",
]
