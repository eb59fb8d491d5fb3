"""Decision-following metrics from per-scene records, and their 95 % bootstrap interval over scenes.

Per scene: recalled = every sample performs the target; precision = the share of samples that perform it and
are reasonable; mAP = (recall + precision) / 2 — the definitions of :class:`arma.metrics.decision
.DecisionFollowing`. With several seeds (runs on the same scene list) a resample draws scenes, and each seed's
metric on the drawn scenes is averaged over the seeds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

DECISION_KEYS = ("recall", "precision", "map")


@dataclass(frozen=True)
class Interval:
    low: float
    high: float


def scene_columns(records: Sequence[Mapping[str, Any]], target: str | None = None) -> dict[str, np.ndarray]:
    """``recalled`` and ``precision`` [S] per scene of the logged targets (not the counterfactual injections),
    keyed in scene order; ``target`` keeps one class."""
    rows = sorted((r for r in records if not r.get("part") and (target is None or r["target"] == target)),
                  key=lambda r: r["key"])
    samples = np.array([r["samples"] for r in rows], dtype=np.float64)
    return {"key": np.array([r["key"] for r in rows]),
            "recalled": np.array([r["performed"] == r["samples"] for r in rows], dtype=np.float64),
            "precision": np.array([r["reasonable"] for r in rows], dtype=np.float64) / np.maximum(samples, 1)}


def decision_point(columns: Sequence[Mapping[str, np.ndarray]]) -> dict[str, float]:
    """Recall, precision, mAP averaged over the seeds' runs (each over its scenes)."""
    recall = float(np.mean([c["recalled"].mean() for c in columns]))
    precision = float(np.mean([c["precision"].mean() for c in columns]))
    return {"recall": recall, "precision": precision, "map": (recall + precision) / 2}


def decision_interval(columns: Sequence[Mapping[str, np.ndarray]], draws: int = 1000,
                      seed: int = 0) -> dict[str, Interval] | None:
    """95 % percentile bootstrap over scenes of :func:`decision_point`; None when the runs' scene lists differ
    (they cannot be resampled jointly) or hold no scene."""
    keys = columns[0]["key"]
    if len(keys) == 0 or any(len(c["key"]) != len(keys) or (c["key"] != keys).any() for c in columns):
        return None
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(keys), size=(draws, len(keys)))                        # [B, S]
    recall = np.mean([c["recalled"][idx].mean(axis=1) for c in columns], axis=0)      # [B]
    precision = np.mean([c["precision"][idx].mean(axis=1) for c in columns], axis=0)  # [B]
    out = {}
    for name, values in (("recall", recall), ("precision", precision), ("map", (recall + precision) / 2)):
        low, high = np.percentile(values, [2.5, 97.5])
        out[name] = Interval(float(low), float(high))
    return out
