"""The decision-following benchmark's scene list (paper App. D.1): scenes whose ego performs one of the five
target classes inside its logged future, mined with the labeler and, on SUMO scenes, confirmed by the
simulator's ground truth (``scene.extras``). Deterministic; saved as a versioned JSON list (version 2; a version 1
list, mined without the onset rule and the counterfactuals, still loads, with a warning).

Rules, per ego (frames after the current one = the future):
- it moves at least ``MIN_TRAVEL`` m over the future (a waiting car performs no maneuver);
- lane change / turn: the target class labels at least ``MIN_FUTURE_FRAMES`` future frames, most of its frames
  lie in the future (the maneuver happens after the injection point), and no other lane change, turn or U-turn
  appears in the future;
- keep lane: every judged future frame is keep lane or stationary, and it performs keep lane by the benchmark's
  own rule (:func:`arma.metrics.decision.performs`);
- the scene has road edges (off-road is judged against them);
- SUMO ground truth agrees: a lane-change maneuver of that side in the future (``sumo_lc_maneuver``) for a lane
  change; a junction connection of that direction (``sumo_conn_dir``) for a turn; neither for keep lane.
- lane change / turn (v2): the onset rule of :mod:`arma.evaluation.decision_onset` (the maneuver starts at least
  ``onset.margin_s`` after the current frame, with the ego along its lane then);
At most ``max_per_class`` scenes per class, picked by a hash of the scenario id (stable under re-mining). Each listed
scene also names its counterfactual targets (:mod:`arma.evaluation.counterfactuals`): the other classes the map
allows, each with how it was found; the refused ones are counted in ``skipped_counterfactuals``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from arma.data.scene import Scene, X, Y
from arma.data.split import iter_scenes
from arma.evaluation.counterfactuals import Counterfactual, CounterfactualRule, counterfactual_targets
from arma.evaluation.decision_onset import (
    LEFT_CONN,
    RIGHT_CONN,
    STRAIGHT_CONN,
    OnsetRule,
    ego_lane,
    momentum_labels,
    momentum_performs,
    onset_rejection,
)
from arma.labels import LabelConfig, label_meta_actions
from arma.labels.config import label_config
from arma.labels.labeler import frame_dt
from arma.labels.meta_action import META_ACTION_NAMES, MetaAction
from arma.metrics.decision import DECISION_CLASSES, KEEP_LANE_SHARE, MANEUVERS, performs
from arma.metrics.offroad import has_road_edges
from arma.utils.atomic import write_bytes_atomic
from arma.utils.errors import MissingInputError, UserError

log = logging.getLogger(__name__)

LIST_FORMAT = "arma-decision-list"
LIST_VERSION = 2
READABLE_VERSIONS = (1, 2)
MIN_TRAVEL = 5.0  # m over the future: less is waiting, not a maneuver
MIN_FUTURE_FRAMES = 10  # 1 s of the target class in the future: a maneuver, not a flicker


def list_name(data: str, split: str) -> str:
    """The file name of a split's current benchmark list (``lists/`` holds the committed ones)."""
    return f"decision-{data}-{split}-v{LIST_VERSION}.json"


@dataclass(frozen=True)
class Candidate:
    scenario_id: str
    target: int  # MetaAction code
    ego_id: int
    confirmed_by: str  # "sumo" (simulator ground truth agrees) or "labeler" (no ground truth in the scene)
    counterfactuals: tuple[Counterfactual, ...] = ()  # other classes the map allows (v2 lists)


def ego_target(scene: Scene, labels: np.ndarray) -> int | None:
    """The benchmark class the ego's logged future performs by the labeler's rules, or None. labels [N, T]."""
    t, ego = scene.current_index, scene.ego_index
    xy = scene.agent_state[ego, :, X:Y + 1]
    valid = scene.agent_valid[ego]
    if not valid[t:].all() or np.linalg.norm(xy[-1] - xy[t]) < MIN_TRAVEL:
        return None
    future, past = labels[ego, t + 1:], labels[ego, :t + 1]
    maneuvers = sorted({int(c) for c in np.unique(future)} & {int(m) for m in MANEUVERS})
    if not maneuvers:
        judged = np.isin(future, [MetaAction.KEEP_LANE, MetaAction.STATIONARY]).all()
        return int(MetaAction.KEEP_LANE) if judged and performs(future[None], MetaAction.KEEP_LANE)[0] else None
    if len(maneuvers) > 1 or maneuvers[0] not in {int(c) for c in DECISION_CLASSES}:
        return None
    target = maneuvers[0]
    in_future, in_past = int((future == target).sum()), int((past == target).sum())
    return target if in_future >= MIN_FUTURE_FRAMES and in_future > in_past else None


def sumo_confirms(scene: Scene, target: int) -> bool | None:
    """Whether the simulator's ground truth of the ego's future agrees with ``target``; None without it."""
    extras = scene.extras
    if "sumo_lc_maneuver" not in extras or "sumo_conn_dir" not in extras:
        return None
    t, ego = scene.current_index, scene.ego_index
    lc = set(np.unique(extras["sumo_lc_maneuver"][ego, t + 1:]).tolist()) - {0}
    conn = set(np.unique(extras["sumo_conn_dir"][ego, t + 1:]).tolist())
    turning = conn - STRAIGHT_CONN
    if target == MetaAction.KEEP_LANE:
        return not lc and not turning
    if target in (MetaAction.LEFT_LANE_CHANGE, MetaAction.RIGHT_LANE_CHANGE):
        return lc == {1 if target == MetaAction.LEFT_LANE_CHANGE else -1} and not turning
    wanted = LEFT_CONN if target == MetaAction.TURN_LEFT else RIGHT_CONN
    return bool(turning) and turning <= wanted


def _counterfactuals(scene: Scene, target: int, lane_row: int, rule: CounterfactualRule, momentum: np.ndarray,
                     skipped: Counter[str]) -> list[Counterfactual]:
    """The scene's counterfactual targets the map allows and the ego's momentum does not already perform (keep
    lane aside); the others counted in ``skipped`` (by why and class)."""
    allowed, refused = counterfactual_targets(scene, target, lane_row, rule)
    for cls, _ in refused:
        skipped[f"not_allowed/{META_ACTION_NAMES[cls]}"] += 1
    kept = []
    for cf in allowed:
        if cf.target != MetaAction.KEEP_LANE and momentum_performs(momentum, cf.target):
            skipped[f"momentum_performs/{META_ACTION_NAMES[cf.target]}"] += 1
        else:
            kept.append(cf)
    return kept


def candidates(scenes: Iterable[Scene], label_cfg: LabelConfig | Mapping[str, Any] | None,
               onset: OnsetRule | None = None, counterfactual: CounterfactualRule | None = None
               ) -> tuple[list[Candidate], Counter[str], Counter[str]]:
    """Benchmark candidates of the scenes, counts of why the other scenes were left out, and counts of the
    counterfactual targets of the candidates that were refused."""
    onset, counterfactual = onset or OnsetRule(), counterfactual or CounterfactualRule()
    cfg = label_config(label_cfg)
    found: list[Candidate] = []
    skipped: Counter[str] = Counter()
    refused: Counter[str] = Counter()
    for scene in scenes:
        if not has_road_edges(scene):
            skipped["no_road_edges"] += 1
            continue
        labels = label_meta_actions(scene, cfg)
        target = ego_target(scene, labels)
        if target is None:
            skipped["no_clean_target"] += 1
            continue
        confirmed = sumo_confirms(scene, target)
        if confirmed is False:
            skipped[f"ground_truth_disagrees/{META_ACTION_NAMES[target]}"] += 1
            continue
        lane, dt = ego_lane(scene, cfg), frame_dt(scene)
        momentum = momentum_labels(scene, cfg, dt)
        rejection = onset_rejection(scene, labels, target, onset, lane, dt, momentum)
        if rejection is not None:
            skipped[f"onset_{rejection}/{META_ACTION_NAMES[target]}"] += 1
            continue
        allowed = [] if lane is None else _counterfactuals(scene, target, lane.row, counterfactual, momentum, refused)
        found.append(Candidate(scene.scenario_id, target, int(scene.agent_id[scene.ego_index]),
                               "labeler" if confirmed is None else "sumo", tuple(allowed)))
    return found, skipped, refused


def _rank(scenario_id: str) -> str:
    return hashlib.sha1(scenario_id.encode()).hexdigest()


def balance(found: list[Candidate], max_per_class: int) -> list[Candidate]:
    """At most ``max_per_class`` per class by scenario-id hash, listed by class then scenario id."""
    out: list[Candidate] = []
    for target in DECISION_CLASSES:
        pool = sorted((c for c in found if c.target == target), key=lambda c: _rank(c.scenario_id))
        out.extend(sorted(pool[:max_per_class], key=lambda c: c.scenario_id))
    return out


def build_list(split_dir: Path, label_cfg: LabelConfig | Mapping[str, Any] | None, max_per_class: int,
               data_name: str, onset: OnsetRule | None = None,
               counterfactual: CounterfactualRule | None = None) -> dict[str, Any]:
    """Mine ``split_dir`` and return the list document (not yet written)."""
    onset, counterfactual = onset or OnsetRule(), counterfactual or CounterfactualRule()
    found, skipped, refused = candidates(iter_scenes(split_dir), label_cfg, onset, counterfactual)
    chosen = balance(found, max_per_class)
    available = Counter(META_ACTION_NAMES[c.target] for c in found)
    counts = Counter(META_ACTION_NAMES[c.target] for c in chosen)
    cf_counts = Counter(META_ACTION_NAMES[cf.target] for c in chosen for cf in c.counterfactuals)
    return {
        "format": LIST_FORMAT, "version": LIST_VERSION, "data": data_name, "split": split_dir.name,
        "rules": {"min_travel_m": MIN_TRAVEL, "min_future_frames": MIN_FUTURE_FRAMES,
                  "keep_lane_share": KEEP_LANE_SHARE, "max_per_class": max_per_class,
                  "onset": dataclasses.asdict(onset), "counterfactual": dataclasses.asdict(counterfactual)},
        "counts": {META_ACTION_NAMES[c]: counts.get(META_ACTION_NAMES[c], 0) for c in DECISION_CLASSES},
        "available": {META_ACTION_NAMES[c]: available.get(META_ACTION_NAMES[c], 0) for c in DECISION_CLASSES},
        "counterfactual_counts": {META_ACTION_NAMES[c]: cf_counts.get(META_ACTION_NAMES[c], 0)
                                  for c in DECISION_CLASSES},
        "skipped": dict(sorted(skipped.items())),
        "skipped_counterfactuals": dict(sorted(refused.items())),  # of every candidate, listed or not
        "scenes": [{"scenario_id": c.scenario_id, "target": META_ACTION_NAMES[c.target], "ego_id": c.ego_id,
                    "confirmed_by": c.confirmed_by,
                    "counterfactuals": [{"target": META_ACTION_NAMES[cf.target], "how": cf.how}
                                        for cf in c.counterfactuals]} for c in chosen],
    }


def write_list(document: Mapping[str, Any], path: Path) -> Path:
    write_bytes_atomic(path, (json.dumps(document, indent=1) + "\n").encode())
    return path


def _benchmark_class(path: Path, field: str, name: Any) -> int:
    if name not in META_ACTION_NAMES or META_ACTION_NAMES.index(name) not in {int(c) for c in DECISION_CLASSES}:
        raise UserError(f"{path}: {field}={name!r} is not a benchmark class")
    return META_ACTION_NAMES.index(name)


def read_list(path: Path) -> list[Candidate]:
    """The scenes of a list file; a wrong format or version fails naming the file and the field, an older version
    loads with a warning naming it."""
    if not path.is_file():
        raise MissingInputError(f"eval.list={path}: no such benchmark list; build it with `python evaluate.py "
                                "eval=decision_list` (see README, Evaluation)")
    doc = json.loads(path.read_text())
    if doc.get("format") != LIST_FORMAT or doc.get("version") not in READABLE_VERSIONS:
        raise UserError(f"{path}: field 'format'/'version' = {doc.get('format')!r}/{doc.get('version')!r}, "
                        f"expected {LIST_FORMAT!r}/one of {list(READABLE_VERSIONS)}")
    if doc["version"] != LIST_VERSION:
        log.warning("%s: a version %d decision list (current: %d): mined without the onset rule, no counterfactual "
                    "targets; rebuild it with `python evaluate.py eval=decision_list`", path, doc["version"],
                    LIST_VERSION)
    out = []
    for i, item in enumerate(doc.get("scenes", [])):
        target = _benchmark_class(path, f"scenes[{i}].target", item.get("target"))
        counterfactuals = tuple(
            Counterfactual(_benchmark_class(path, f"scenes[{i}].counterfactuals[{j}].target", cf.get("target")),
                           str(cf.get("how", "")))
            for j, cf in enumerate(item.get("counterfactuals", [])))
        out.append(Candidate(str(item["scenario_id"]), target, int(item["ego_id"]),
                             str(item.get("confirmed_by", "labeler")), counterfactuals))
    return out
