"""Per-scenario realism scores (the official SimAgentMetrics fields and leaderboard buckets) and their aggregation.

``score_scenario`` = ``compute_features`` (geometry, once per scenario) + ``score_features``
(likelihoods under a challenge config). Every likelihood is the exp of the mean log-likelihood of
the logged feature under the rollouts' histogram (or Bernoulli), over the logged-valid steps (or
over the evaluated objects for the per-object indicators); the meta-metric is their weighted sum
and each bucket their weighted mean within the bucket. ``aggregate`` is the official plain mean
over scenarios.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from arma.data.scene import Scene
from arma.metrics.realism.config import BUCKETS, METRIC_NAMES, MetricsConfig, Quirks, get_config
from arma.metrics.realism.features import kinematic_features, kinematic_validity
from arma.metrics.realism.inputs import DT, Batch, build_batch
from arma.metrics.realism.interaction import distance_to_nearest_object, time_to_collision
from arma.metrics.realism.likelihood import bernoulli_log_likelihood, histogram_log_likelihood, mean_likelihood
from arma.metrics.realism.map_features import distance_to_road_edge, road_edge_segments
from arma.metrics.realism.traffic_light import red_light_violation

KINEMATIC = BUCKETS["kinematic_metrics"]
RATE_FIELDS = ("simulated_collision_rate", "simulated_offroad_rate", "simulated_traffic_light_violation_rate")
# The official per-scenario fields (score_features returns these, then the BUCKET_FIELDS derived from them).
SCENARIO_FIELDS = ("metametric", "average_displacement_error", "min_average_displacement_error",
                   *(f"{n}_likelihood" for n in METRIC_NAMES), *RATE_FIELDS)
BUCKET_FIELDS = ("realism_meta_metric", *BUCKETS, "min_ade")


@dataclass
class Features:
    """Per-step features of the evaluated objects; sample 0 is the log, 1..R the rollouts."""

    kinematics: dict[str, Tensor]  # name -> float64 [S, E, 80]
    distance_to_nearest_object: Tensor  # float64 [S, E, 80]
    time_to_collision: Tensor  # float64 [S, E, 80]
    distance_to_road_edge: Tensor  # float64 [S, E, 80]
    traffic_light_violation: Tensor  # bool [S, E, 80]
    log_valid: Tensor  # bool [E, 91]
    is_vehicle: Tensor  # bool [E]
    displacement: Tensor  # float64 [R, E, 91], 3D distance of each rollout to the log
    current_index: int
    quirks: Quirks


@contextmanager
def torch_threads(num: int | None) -> Iterator[None]:
    """Run the block with ``num`` intra-op threads (None: leave as is), restoring the setting afterwards."""
    before = torch.get_num_threads()
    if num is not None:
        torch.set_num_threads(num)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def compute_features(scene: Scene, object_id: np.ndarray | Tensor, x: np.ndarray | Tensor, y: np.ndarray | Tensor,
                     z: np.ndarray | Tensor, heading: np.ndarray | Tensor, official_quirks: bool | Quirks = True,
                     distance_cap: float | None = None, threads: int | None = 1) -> Features:
    """Check the inputs (ValueError naming the scene and the field) and compute every per-step feature.

    Distances to the nearest object of at least ``distance_cap`` (when given) may be reported as
    1e10; pass the histogram's upper edge, past which every value scores alike. ``threads``: torch
    intra-op threads while computing (1 by default: the tensors are small, and on a busy machine
    parallel kernels are several times slower; None keeps the process setting).
    """
    quirks = Quirks.of(official_quirks)
    with torch_threads(threads):
        b = build_batch(scene, object_id, x, y, z, heading)
        return _features(b, scene, quirks, distance_cap)


def _kinematics(x: Tensor, y: Tensor, z: Tensor, heading: Tensor) -> dict[str, Tensor]:
    """Kinematic features in float32, the official precision (see features.py). [S, E, T] each -> float64."""
    single = [t.to(torch.float32) for t in (x, y, z, heading)]
    return {k: v.double() for k, v in kinematic_features(*single, DT).items()}


def _features(b: Batch, scene: Scene, quirks: Quirks, distance_cap: float | None) -> Features:
    ev, cur, future = b.eval_index, b.current_index, b.future
    x, y, z, heading, valid = (t[:, ev] for t in (b.x, b.y, b.z, b.heading, b.valid))  # [S, E, T]
    length, width, height = (t[ev] for t in (b.length, b.width, b.height))  # [E, T]
    # Every sim agent (valid at the current step: a later track never counts) at the steps it is valid (the log's
    # validity for the log, all steps for rollouts), with its current-step box, as the official
    # metric_features.compute_metric_features passes them to compute_distance_to_nearest_object.
    dist = distance_to_nearest_object(future(b.x), future(b.y), future(b.heading), future(b.length),
                                      future(b.width), future(b.valid), ev, beyond=distance_cap)
    ttc = time_to_collision(b.x[..., cur:], b.y[..., cur:], b.heading[..., cur:], b.length[:, cur:],
                            b.width[:, cur:], b.valid[..., cur:], ev, DT)
    edge = distance_to_road_edge(*(future(t) for t in (x, y, z, heading, length, width, height, valid)),
                                 road_edge_segments(scene))
    red = red_light_violation(x[..., cur:], y[..., cur:], future(valid), scene, official=quirks.lane_search_bug)
    xyz = torch.stack([x, y, z], dim=-1)  # [S, E, T, 3]
    return Features(kinematics={k: future(v) for k, v in _kinematics(x, y, z, heading).items()},
                    distance_to_nearest_object=dist, time_to_collision=ttc, distance_to_road_edge=edge,
                    traffic_light_violation=red, log_valid=b.log_valid[ev], is_vehicle=b.is_vehicle,
                    displacement=(xyz[1:] - xyz[:1]).norm(dim=-1), current_index=cur, quirks=quirks)


def _indicator(per_step: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Whether it ever happens over the valid steps: log [E], rollouts [R, E]. per_step [S, E, T], valid [E, T]."""
    ever = (per_step & valid).any(dim=-1)
    return ever[0], ever[1:]


def _likelihoods(f: Features, cfg: MetricsConfig) -> dict[str, float]:
    """Every ``*_likelihood`` field."""
    q, cur = f.quirks, f.current_index
    valid = f.log_valid[:, cur + 1:]  # [E, 80]
    vehicle_valid = valid & f.is_vehicle[:, None]
    if q.kinematic_validity_after_slicing:
        speed_valid, accel_valid = kinematic_validity(valid)
    else:
        speed_valid, accel_valid = (v[:, cur + 1:] for v in kinematic_validity(f.log_valid))
    series = {name: (f.kinematics[name], speed_valid if name.endswith("speed") else accel_valid) for name in KINEMATIC}
    series["distance_to_nearest_object"] = (f.distance_to_nearest_object, valid)
    series["time_to_collision"] = (f.time_to_collision, vehicle_valid)
    series["distance_to_road_edge"] = (f.distance_to_road_edge, valid)
    out = {}
    for name, (values, mask) in series.items():
        ll = histogram_log_likelihood(values[0], values[1:], cfg[name], nan_last_bin=q.nan_in_last_bin)
        out[name] = mean_likelihood(ll, mask)
    events = {"collision_indication": (f.distance_to_nearest_object < 0, valid),
              "offroad_indication": (f.distance_to_road_edge > 0, valid),
              "traffic_light_violation": (f.traffic_light_violation, vehicle_valid)}
    for name, (per_step, mask) in events.items():
        log, sim = _indicator(per_step, mask)
        out[name] = float(torch.exp(bernoulli_log_likelihood(log, sim, cfg[name]).mean()))
    return {f"{name}_likelihood": out[name] for name in METRIC_NAMES}


def _rates(f: Features) -> dict[str, float]:
    """Fractions of (rollout, evaluated object) pairs that ever collide, go off-road, run a red light."""
    valid = f.log_valid[:, f.current_index + 1:]  # [E, 80]
    red_valid = valid if f.quirks.red_light_rate_all_types else valid & f.is_vehicle[:, None]
    collision, offroad, red_light = RATE_FIELDS
    return {collision: _rate(f.distance_to_nearest_object < 0, valid),
            offroad: _rate(f.distance_to_road_edge > 0, valid),
            red_light: _rate(f.traffic_light_violation, red_valid)}


def _rate(per_step: Tensor, valid: Tensor) -> float:
    return float(_indicator(per_step, valid)[1].double().mean())


def score_features(f: Features, config: str | MetricsConfig = "2025") -> dict[str, float]:
    """Every official per-scenario field plus the bucket scores, from features."""
    cfg = get_config(config)
    likelihoods = _likelihoods(f, cfg)
    ade = _ade(f)  # [R, E]
    result = {"metametric": sum(cfg.weight(n) * likelihoods[f"{n}_likelihood"] for n in METRIC_NAMES),
              "average_displacement_error": float(ade.nanmean()),
              "min_average_displacement_error": float(ade.nanmean(dim=1).min()),
              **likelihoods, **_rates(f)}
    return {**result, **buckets(result, cfg)}


def _ade(f: Features) -> Tensor:
    """Per rollout and object, the mean 3D displacement over log-valid steps -> [R, E] (NaN: no valid step)."""
    valid = f.log_valid.clone()
    if not f.quirks.ade_over_history:
        valid[:, :f.current_index + 1] = False
    total = torch.where(valid, f.displacement, 0.0).sum(dim=-1)
    return total / valid.sum(dim=-1)


def buckets(metrics: dict[str, float], config: str | MetricsConfig = "2025") -> dict[str, float]:
    """The leaderboard's bucketed scores: each bucket the weight-normalised mean of its likelihoods."""
    cfg = get_config(config)
    out = {"realism_meta_metric": metrics["metametric"]}
    for bucket, names in BUCKETS.items():
        weights = sum(cfg.weight(n) for n in names)
        if weights == 0:
            raise ValueError(f"config {cfg.name!r}: bucket {bucket!r} has zero total weight")
        out[bucket] = sum(cfg.weight(n) * metrics[f"{n}_likelihood"] for n in names) / weights
    out["min_ade"] = metrics["min_average_displacement_error"]
    return out


def score_scenario(scene: Scene, object_id: np.ndarray | Tensor, x: np.ndarray | Tensor, y: np.ndarray | Tensor,
                   z: np.ndarray | Tensor, heading: np.ndarray | Tensor, config: str | MetricsConfig = "2025", *,
                   official_quirks: bool | Quirks = True, threads: int | None = 1) -> dict[str, float]:
    """The official per-scenario metrics and bucket scores of rollouts x, y, z, heading [R, A, 80].

    ``object_id`` [A] must list exactly the objects valid at the current step (any order).
    ``official_quirks=False`` (or a Quirks) selects the corrected variants; ``threads`` as in
    compute_features. Raises ValueError naming the scene and the field on bad input.
    """
    cfg = get_config(config)
    cap = cfg["distance_to_nearest_object"].max_val
    features = compute_features(scene, object_id, x, y, z, heading, official_quirks, cap, threads)
    with torch_threads(threads):
        return score_features(features, cfg)


def aggregate(per_scene: list[dict[str, float]], config: str | MetricsConfig = "2025") -> dict[str, float]:
    """Dataset-level scores: the plain mean of every field over scenarios (as the official), buckets from the means."""
    if not per_scene:
        raise ValueError("aggregate needs at least one scenario")
    names = [k for k in per_scene[0] if k not in BUCKET_FIELDS]
    mean = {k: float(np.mean([m[k] for m in per_scene])) for k in names}
    return {**mean, **buckets(mean, config)}
