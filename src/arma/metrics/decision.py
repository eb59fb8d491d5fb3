"""Decision following (paper §5, App. D.2): does a sampled trajectory perform the target meta-action, and is it a
reasonable one? Recall, precision and mAP over benchmark scenes as a DDP-synced ``torchmetrics`` Metric.

Inputs are frame-level labels of sampled futures (the labeler run on the rollouts), boxes and states as arrays:
any model's samples can be scored.

- *performs*: the target class appears among the future labels (the labeler already merges runs shorter than
  its minimum duration); for keep lane: no lane change, turn or U-turn in the future and keep lane for more than
  ``KEEP_LANE_SHARE`` of it (an ego that stops for good does not drive along its lane).
- *reasonable*: no collision (the ego box overlaps another agent's box at a frame where both exist), no off-road
  (an ego box corner beyond a road edge), no lane change or turn other than the target, and kinematically feasible
  (acceleration and yaw rate within the token grid's range).
- recall = share of scenes where all N samples perform the target; precision = per scene the share of samples
  that perform it and are reasonable, averaged over scenes; mAP = (recall + precision) / 2, which is what the
  paper's tables report (it holds in every row of them).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

from arma.geometry.boxes import box_corners, boxes_overlap
from arma.labels.meta_action import META_ACTION_NAMES, MetaAction

# The paper's five benchmark classes.
DECISION_CLASSES = (MetaAction.KEEP_LANE, MetaAction.LEFT_LANE_CHANGE, MetaAction.RIGHT_LANE_CHANGE,
                    MetaAction.TURN_LEFT, MetaAction.TURN_RIGHT)
MANEUVERS = frozenset({MetaAction.LEFT_LANE_CHANGE, MetaAction.RIGHT_LANE_CHANGE, MetaAction.TURN_LEFT,
                       MetaAction.TURN_RIGHT, MetaAction.LEFT_U_TURN, MetaAction.RIGHT_U_TURN})
_MANEUVER_CODES = np.array(sorted(int(c) for c in MANEUVERS))
KEEP_LANE_SHARE = 0.5  # of the future frames: keeping the lane is most of what the ego does


def performs(labels: np.ndarray, target: int) -> np.ndarray:
    """Whether each sample's future labels [R, F] (MetaAction codes) perform ``target``. -> bool [R]."""
    if target == MetaAction.KEEP_LANE:
        keep = (labels == MetaAction.KEEP_LANE).sum(axis=1) > KEEP_LANE_SHARE * labels.shape[1]
        return ~np.isin(labels, _MANEUVER_CODES).any(axis=1) & keep
    return (labels == target).any(axis=1)


def other_maneuver(labels: np.ndarray, target: int) -> np.ndarray:
    """Whether a sample performs a lane change, turn or U-turn other than ``target``. labels [R, F] -> bool [R]."""
    others = _MANEUVER_CODES[_MANEUVER_CODES != target]
    return np.isin(labels, others).any(axis=1)


def collides(ego: np.ndarray, others: np.ndarray, others_valid: np.ndarray) -> np.ndarray:
    """Whether the ego's box overlaps another box at some frame. Boxes are (x, y, heading, length, width):
    ego [R, F, 5], others [R, A, F, 5], others_valid [R, A, F] -> bool [R]."""
    if others.shape[1] == 0:
        return np.zeros(ego.shape[0], bool)
    a = box_corners(*(ego[..., i] for i in range(5)))[:, None]  # [R, 1, F, 4, 2]
    b = box_corners(*(others[..., i] for i in range(5)))  # [R, A, F, 4, 2]
    return (boxes_overlap(a, b) & others_valid).any(axis=(1, 2))


def feasible(speed: np.ndarray, heading: np.ndarray, dt: float, max_acc: float, max_yaw_rate: float,
             tolerance: float = 1e-3) -> np.ndarray:
    """Whether acceleration and yaw rate stay within the bounds. speed, heading [R, F+1] (the current frame first)
    -> bool [R]."""
    acc = np.diff(speed, axis=1) / dt
    yaw = np.diff(np.unwrap(heading, axis=1), axis=1) / dt
    return (np.abs(acc) <= max_acc * (1 + tolerance)).all(axis=1) & \
        (np.abs(yaw) <= max_yaw_rate * (1 + tolerance)).all(axis=1)


def held_frames(meta_actions: np.ndarray, target: int) -> np.ndarray:
    """Per sample, how many generated frames the target stays in force from the first one on: the length of the
    leading run of ``target`` in its meta-actions [R, S] (the c_t fed at each step). -> int [R]."""
    differs = meta_actions != target
    return np.where(differs.any(axis=1), differs.argmax(axis=1), meta_actions.shape[1])


def class_names(classes: tuple[int, ...] = tuple(int(c) for c in DECISION_CLASSES)) -> list[str]:
    return [META_ACTION_NAMES[c] for c in classes]


CAUSES = ("collision", "offroad", "other_maneuver", "infeasible")  # why a sample is not reasonable (may overlap)
PARTS = ("", "counterfactual/")  # the logged targets, and the counterfactual ones (the log does another maneuver)


class DecisionFollowing(Metric):
    """Recall / precision / mAP of decision following, overall and per target class, with scene counts; the
    per-sample follow rate, the rate of each cause of unreasonable samples, and the injection gain (follow rate with
    the target injected minus the same model's follow rate without an injection); separately for the logged targets
    and the counterfactual ones.

    ``update(target [S], performed [S], reasonable [S], samples [S], ...)``: per scene the target class, how many of
    its samples perform the target, how many perform it and are reasonable, and how many samples there are;
    optionally ``causes`` [S, 4] (samples with each of :data:`CAUSES`), ``free_performed`` [S] (samples that perform
    the target with no injection, -1 where not measured), ``counterfactual`` [S] bool and ``held`` [S] (the frames
    the target stayed in force, summed over the samples, see :func:`held_frames`; -1 for a model without a
    meta-action input). States are sums, reduced by summation across processes.
    """

    full_state_update = False

    def __init__(self, classes: tuple[int, ...] = tuple(int(c) for c in DECISION_CLASSES), **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.classes = tuple(int(c) for c in classes)
        shape = (len(PARTS), len(self.classes))
        for name in ("scenes", "recalled", "precision_sum", "samples", "performed", "free_samples", "free_performed",
                     "held_samples", "held"):
            self.add_state(name, default=torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("causes", default=torch.zeros((*shape, len(CAUSES)), dtype=torch.float64), dist_reduce_fx="sum")

    def _column(self, target: Tensor) -> Tensor:
        lookup = torch.full((max(self.classes) + 2,), -1, dtype=torch.long, device=target.device)
        lookup[torch.tensor(self.classes, device=target.device)] = torch.arange(len(self.classes),
                                                                                device=target.device)
        column = lookup[target.clamp(-1, max(self.classes) + 1)]
        if (column < 0).any():
            raise ValueError(f"target classes {sorted(set(target[column < 0].tolist()))} are not benchmark classes "
                             f"{list(self.classes)}")
        return column

    def update(self, target: Tensor, performed: Tensor, reasonable: Tensor, samples: Tensor,
               causes: Tensor | None = None, free_performed: Tensor | None = None,
               counterfactual: Tensor | None = None, held: Tensor | None = None) -> None:
        target, samples = target.long(), samples.double()
        performed, reasonable = performed.double(), reasonable.double()
        if (samples <= 0).any() or (performed > samples).any() or (reasonable > performed).any():
            raise ValueError("decision update: need 0 <= reasonable <= performed <= samples and samples > 0")
        free = torch.full_like(samples, -1.0) if free_performed is None else free_performed.double()
        if (free > samples).any():
            raise ValueError("decision update: need free_performed <= samples")
        part = torch.zeros_like(target) if counterfactual is None else counterfactual.long()
        cell = part * len(self.classes) + self._column(target)  # [S] into the flattened [parts, classes]

        def add(state: Tensor, values: Tensor) -> None:
            state.view(-1, *state.shape[2:]).index_add_(0, cell, values)

        add(self.scenes, torch.ones_like(samples))
        add(self.recalled, (performed == samples).double())
        add(self.precision_sum, reasonable / samples)
        add(self.samples, samples)
        add(self.performed, performed)
        measured = free >= 0
        add(self.free_samples, torch.where(measured, samples, 0.0))
        add(self.free_performed, free.clamp_min(0.0))
        if causes is not None:
            add(self.causes, causes.double())
        if held is not None:
            held = held.double()
            add(self.held_samples, torch.where(held >= 0, samples, 0.0))
            add(self.held, held.clamp_min(0.0))

    def compute(self) -> dict[str, Tensor]:
        """``recall``, ``precision``, ``map``, ``scenes``, ``sample_follow_rate``, ``<cause>_rate``, and where
        measured ``free_follow_rate``, ``injection_gain`` and ``target_held_frames`` (mean per sample), overall and
        ``<name>/<class>``; the same for the counterfactual targets under ``counterfactual/``."""
        out: dict[str, Tensor] = {}

        def put(key: str, part: int, cols: slice | int) -> None:
            total = lambda state: state[part, cols].sum(0) if isinstance(cols, slice) else state[part, cols]  # noqa: E731
            scenes = total(self.scenes)
            if scenes.item() == 0 and (part or key):
                return
            prefix, suffix = PARTS[part], key
            recall, prec = total(self.recalled) / scenes.clamp_min(1), total(self.precision_sum) / scenes.clamp_min(1)
            samples = total(self.samples)
            out[f"{prefix}recall{suffix}"], out[f"{prefix}precision{suffix}"] = recall, prec
            out[f"{prefix}map{suffix}"] = (recall + prec) / 2
            out[f"{prefix}scenes{suffix}"] = scenes
            samples = samples.clamp_min(1)
            follow = total(self.performed) / samples
            out[f"{prefix}sample_follow_rate{suffix}"] = follow
            causes = total(self.causes)
            for i, cause in enumerate(CAUSES):
                out[f"{prefix}{cause}_rate{suffix}"] = causes[i] / samples
            free_samples = total(self.free_samples)
            if free_samples.item() > 0:
                free = total(self.free_performed) / free_samples
                out[f"{prefix}free_follow_rate{suffix}"] = free
                out[f"{prefix}injection_gain{suffix}"] = follow - free
            held_samples = total(self.held_samples)
            if held_samples.item() > 0:
                out[f"{prefix}target_held_frames{suffix}"] = total(self.held) / held_samples

        for part in range(len(PARTS)):
            put("", part, slice(None))
            for i, name in enumerate(class_names(self.classes)):
                put(f"/{name}", part, i)
        return out
