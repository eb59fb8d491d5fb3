"""The decision-following benchmark's scene list (paper App. D.1): scenes whose ego performs one of the five
target classes inside its logged future, mined with the labeler and, on SUMO scenes, confirmed by the
simulator's ground truth (``scene.extras``). Deterministic; saved as a versioned JSON list.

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
At most ``max_per_class`` scenes per class, picked by a hash of the scenario id (stable under re-mining).
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from arma.data.scene import Scene, X, Y
from arma.data.split import iter_scenes
from arma.labels import LabelConfig, label_meta_actions
from arma.labels.meta_action import META_ACTION_NAMES, MetaAction
from arma.metrics.decision import DECISION_CLASSES, KEEP_LANE_SHARE, MANEUVERS, performs
from arma.metrics.offroad import has_road_edges
from arma.utils.atomic import write_bytes_atomic

LIST_FORMAT = "arma-decision-list"
LIST_VERSION = 1
MIN_TRAVEL = 5.0  # m over the future: less is waiting, not a maneuver
MIN_FUTURE_FRAMES = 10  # 1 s of the target class in the future: a maneuver, not a flicker
_LEFT_CONN, _RIGHT_CONN, _STRAIGHT_CONN = {2, 5}, {3, 6}, {0, 1}  # sumo_conn_dir codes (map_build.CONN_DIR_CODES)


@dataclass(frozen=True)
class Candidate:
    scenario_id: str
    target: int  # MetaAction code
    ego_id: int
    confirmed_by: str  # "sumo" (simulator ground truth agrees) or "labeler" (no ground truth in the scene)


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
    turning = conn - _STRAIGHT_CONN
    if target == MetaAction.KEEP_LANE:
        return not lc and not turning
    if target in (MetaAction.LEFT_LANE_CHANGE, MetaAction.RIGHT_LANE_CHANGE):
        return lc == {1 if target == MetaAction.LEFT_LANE_CHANGE else -1} and not turning
    wanted = _LEFT_CONN if target == MetaAction.TURN_LEFT else _RIGHT_CONN
    return bool(turning) and turning <= wanted


def candidates(scenes: Iterable[Scene], label_cfg: LabelConfig | Mapping[str, Any] | None) -> tuple[
        list[Candidate], Counter[str]]:
    """Benchmark candidates of the scenes, and counts of why the others were left out."""
    found: list[Candidate] = []
    skipped: Counter[str] = Counter()
    for scene in scenes:
        if not has_road_edges(scene):
            skipped["no_road_edges"] += 1
            continue
        target = ego_target(scene, label_meta_actions(scene, label_cfg))
        if target is None:
            skipped["no_clean_target"] += 1
            continue
        confirmed = sumo_confirms(scene, target)
        if confirmed is False:
            skipped[f"ground_truth_disagrees/{META_ACTION_NAMES[target]}"] += 1
            continue
        found.append(Candidate(scene.scenario_id, target, int(scene.agent_id[scene.ego_index]),
                               "labeler" if confirmed is None else "sumo"))
    return found, skipped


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
               data_name: str) -> dict[str, Any]:
    """Mine ``split_dir`` and return the list document (not yet written)."""
    found, skipped = candidates(iter_scenes(split_dir), label_cfg)
    chosen = balance(found, max_per_class)
    available = Counter(META_ACTION_NAMES[c.target] for c in found)
    counts = Counter(META_ACTION_NAMES[c.target] for c in chosen)
    return {
        "format": LIST_FORMAT, "version": LIST_VERSION, "data": data_name, "split": split_dir.name,
        "rules": {"min_travel_m": MIN_TRAVEL, "min_future_frames": MIN_FUTURE_FRAMES,
                  "keep_lane_share": KEEP_LANE_SHARE, "max_per_class": max_per_class},
        "counts": {META_ACTION_NAMES[c]: counts.get(META_ACTION_NAMES[c], 0) for c in DECISION_CLASSES},
        "available": {META_ACTION_NAMES[c]: available.get(META_ACTION_NAMES[c], 0) for c in DECISION_CLASSES},
        "skipped": dict(sorted(skipped.items())),
        "scenes": [{"scenario_id": c.scenario_id, "target": META_ACTION_NAMES[c.target], "ego_id": c.ego_id,
                    "confirmed_by": c.confirmed_by} for c in chosen],
    }


def write_list(document: Mapping[str, Any], path: Path) -> Path:
    write_bytes_atomic(path, (json.dumps(document, indent=1) + "\n").encode())
    return path


def read_list(path: Path) -> list[Candidate]:
    """The scenes of a list file; a wrong format or version fails naming the file and the field."""
    if not path.is_file():
        raise FileNotFoundError(f"eval.list={path}: no such benchmark list; build it with `python evaluate.py "
                                "eval=decision_list` (see README, Evaluation)")
    doc = json.loads(path.read_text())
    if doc.get("format") != LIST_FORMAT or doc.get("version") != LIST_VERSION:
        raise ValueError(f"{path}: field 'format'/'version' = {doc.get('format')!r}/{doc.get('version')!r}, "
                         f"expected {LIST_FORMAT!r}/{LIST_VERSION}")
    out = []
    for i, item in enumerate(doc.get("scenes", [])):
        name = item.get("target")
        if name not in META_ACTION_NAMES or META_ACTION_NAMES.index(name) not in {int(c) for c in DECISION_CLASSES}:
            raise ValueError(f"{path}: scenes[{i}].target={name!r} is not a benchmark class")
        out.append(Candidate(str(item["scenario_id"]), META_ACTION_NAMES.index(name), int(item["ego_id"]),
                             str(item.get("confirmed_by", "labeler"))))
    return out
