"""One meta-action per agent over a fixed future interval, for the long-interval baselines.

Rules (``long_interval.rule``):
- ``first_maneuver``: the first lane change / turn / U-turn whose run *starts* inside
  [start, end]; else STATIONARY when more than ``stationary_fraction`` of the interval's judged
  frames are stationary; else KEEP_LANE.
- ``majority``: the most frequent judged class in the interval (ties go to the lower code).
An agent without a judged frame in the interval gets IGNORE.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from arma.labels.config import LabelConfig, LongIntervalConfig, label_config
from arma.labels.meta_action import NUM_META_ACTIONS, MetaAction
from arma.labels.runs import find_runs
from arma.utils.errors import UserError

RULES = ("first_maneuver", "majority")


def long_interval_labels(frame_labels: np.ndarray,
                         cfg: LabelConfig | Mapping[str, Any] | None = None) -> np.ndarray:
    """Per-agent labels int8 [N] from frame-level labels int8 [N, T]."""
    li: LongIntervalConfig = label_config(cfg).long_interval
    if li.rule not in RULES:
        raise UserError(f"labels.long_interval.rule={li.rule!r}, expected one of {RULES}")
    n, t = frame_labels.shape
    if not 0 <= li.start <= li.end < t:
        raise UserError(f"labels.long_interval start={li.start}, end={li.end} outside the {t} frames")
    window = frame_labels[:, li.start:li.end + 1]  # [N, W]
    counts = np.stack([(window == c).sum(axis=1) for c in range(NUM_META_ACTIONS)], axis=1)  # [N, C]
    judged = counts.sum(axis=1)  # [N]
    out = np.full(n, MetaAction.IGNORE, np.int8)
    if li.rule == "majority":
        out[judged > 0] = np.argmax(counts, axis=1)[judged > 0]
        return out

    stationary = counts[:, MetaAction.STATIONARY] > li.stationary_fraction * judged
    out[judged > 0] = np.where(stationary, MetaAction.STATIONARY, MetaAction.KEEP_LANE)[judged > 0]
    runs = find_runs(frame_labels)
    maneuver = (runs.value > MetaAction.KEEP_LANE) & (runs.start >= li.start) & (runs.start <= li.end)
    agent, value = runs.agent[maneuver], runs.value[maneuver]
    first = np.unique(agent, return_index=True)[1]  # runs are in time order within an agent
    out[agent[first]] = value[first]
    return out
