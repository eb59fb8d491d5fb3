"""Intent interpretation (paper App. E.1): meta-action prediction accuracy, per-class F1 and the confusion matrix,
and how often a rollout returns to keep lane once an injected maneuver is done. Arrays in, DDP-synced sums."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

from arma.labels.meta_action import META_ACTION_NAMES, NUM_META_ACTIONS, MetaAction


def confusion(predicted: np.ndarray, target: np.ndarray, classes: int = NUM_META_ACTIONS) -> np.ndarray:
    """Counts [target, predicted] over entries with target >= 0. predicted, target [...] -> int64 [C, C]."""
    keep = target >= 0
    flat = target[keep].astype(np.int64) * classes + predicted[keep].astype(np.int64)
    return np.bincount(flat, minlength=classes * classes).reshape(classes, classes)


def maneuver_end(labels: np.ndarray, target: int) -> np.ndarray:
    """Per sample, the last future step of its first run of ``target`` if that run ends before the horizon,
    else -1 (not performed, or still under way at the end). labels [R, S] -> int64 [R]."""
    out = np.full(labels.shape[0], -1, np.int64)
    for r, row in enumerate(labels == target):
        hits = np.flatnonzero(row)
        if hits.size == 0:
            continue
        run_end = hits[0] + int(np.argmin(np.append(row[hits[0]:], False)))  # first step after the run
        if run_end < row.size:
            out[r] = run_end - 1
    return out


def returns_to_keep_lane(meta_actions: np.ndarray, end: np.ndarray, window: int) -> np.ndarray:
    """Whether the model's own meta-action is keep lane at some step within ``window`` steps after each sample's
    maneuver ``end`` [R] (-1 = not counted). meta_actions [R, S] -> bool [R]."""
    out = np.zeros(end.shape[0], bool)
    for r, e in enumerate(end):
        if e >= 0:
            out[r] = bool((meta_actions[r, e + 1:e + 1 + window] == MetaAction.KEEP_LANE).any())
    return out


class IntentMetric(Metric):
    """Sums of the confusion matrix and of the return-to-keep-lane counts."""

    full_state_update = False

    def __init__(self, classes: int = NUM_META_ACTIONS, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.classes = classes
        self.add_state("confusion", default=torch.zeros(classes, classes, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("finished", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("returned", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, confusion: Tensor | None = None, finished: int = 0, returned: int = 0) -> None:
        if confusion is not None:
            self.confusion += confusion.to(self.confusion)
        if returned > finished:
            raise ValueError(f"intent update: returned={returned} > finished={finished}")
        self.finished += finished
        self.returned += returned

    def compute(self) -> dict[str, Tensor]:
        """``meta_acc``, ``meta_f1/<class>`` (classes with support), ``meta_f1_macro``, ``confusion``
        [target, predicted], ``return_rate`` and its denominator ``maneuvers_finished``."""
        cm = self.confusion
        tp, support, predicted = cm.diagonal(), cm.sum(dim=1), cm.sum(dim=0)
        f1 = 2 * tp / (support + predicted).clamp_min(1)
        out: dict[str, Tensor] = {"meta_acc": tp.sum() / cm.sum().clamp_min(1), "confusion": cm,
                                  "frames": cm.sum()}
        present = support > 0
        for c in torch.nonzero(present).flatten().tolist():
            out[f"meta_f1/{META_ACTION_NAMES[c]}"] = f1[c]
        out["meta_f1_macro"] = f1[present].mean() if present.any() else f1.new_zeros(())
        out["maneuvers_finished"] = self.finished
        out["return_rate"] = self.returned / self.finished if self.finished > 0 else torch.tensor(float("nan"))
        return out
