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


def class_names(classes: tuple[int, ...] = tuple(int(c) for c in DECISION_CLASSES)) -> list[str]:
    return [META_ACTION_NAMES[c] for c in classes]


class DecisionFollowing(Metric):
    """Recall / precision / mAP of decision following, overall and per target class, with scene counts.

    ``update(target [S], performed [S], reasonable [S], samples [S])``: per scene the target class, how many of
    its samples perform the target, how many perform it and are reasonable, and how many samples there are.
    States are sums, reduced by summation across processes.
    """

    full_state_update = False

    def __init__(self, classes: tuple[int, ...] = tuple(int(c) for c in DECISION_CLASSES), **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.classes = tuple(int(c) for c in classes)
        c = len(self.classes)
        for name in ("scenes", "recalled", "precision_sum", "samples", "performed"):
            self.add_state(name, default=torch.zeros(c, dtype=torch.float64), dist_reduce_fx="sum")

    def _column(self, target: Tensor) -> Tensor:
        lookup = torch.full((max(self.classes) + 2,), -1, dtype=torch.long, device=target.device)
        lookup[torch.tensor(self.classes, device=target.device)] = torch.arange(len(self.classes),
                                                                                device=target.device)
        column = lookup[target.clamp(-1, max(self.classes) + 1)]
        if (column < 0).any():
            raise ValueError(f"target classes {sorted(set(target[column < 0].tolist()))} are not benchmark classes "
                             f"{list(self.classes)}")
        return column

    def update(self, target: Tensor, performed: Tensor, reasonable: Tensor, samples: Tensor) -> None:
        target, samples = target.long(), samples.double()
        performed, reasonable = performed.double(), reasonable.double()
        if (samples <= 0).any() or (performed > samples).any() or (reasonable > performed).any():
            raise ValueError("decision update: need 0 <= reasonable <= performed <= samples and samples > 0")
        column = self._column(target)
        self.scenes.index_add_(0, column, torch.ones_like(samples))
        self.recalled.index_add_(0, column, (performed == samples).double())
        self.precision_sum.index_add_(0, column, reasonable / samples)
        self.samples.index_add_(0, column, samples)
        self.performed.index_add_(0, column, performed)

    def compute(self) -> dict[str, Tensor]:
        """``recall``, ``precision``, ``map``, ``scenes``, ``sample_follow_rate`` overall and ``<name>/<class>``."""
        out: dict[str, Tensor] = {}

        def put(prefix: str, scenes: Tensor, recalled: Tensor, precision: Tensor, samples: Tensor,
                performed: Tensor) -> None:
            n = scenes.clamp_min(1)
            recall, prec = recalled / n, precision / n
            out[f"recall{prefix}"], out[f"precision{prefix}"] = recall, prec
            out[f"map{prefix}"] = (recall + prec) / 2
            out[f"scenes{prefix}"] = scenes
            out[f"sample_follow_rate{prefix}"] = performed / samples.clamp_min(1)

        put("", self.scenes.sum(), self.recalled.sum(), self.precision_sum.sum(), self.samples.sum(),
            self.performed.sum())
        for i, name in enumerate(class_names(self.classes)):
            if self.scenes[i] > 0:
                put(f"/{name}", self.scenes[i], self.recalled[i], self.precision_sum[i], self.samples[i],
                    self.performed[i])
        return out
