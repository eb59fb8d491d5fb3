"""Validate the labeler against simulator ground truth (SUMO scenes' ``extras``).

Ground truth per frame, same priority as the labeler: IGNORE (invalid / not a vehicle) >
STATIONARY (speed < ``gt_stationary_speed``) > U-turn > turn > lane change (SUMO's lateral maneuver
span holding SUMO's lane switch, else +-``gt_lc_event_half_frames`` around a switch outside every
span; spans without a switch are "don't care") > keep lane. Turns (``gt_partial_turn``): ``angle``
judges each junction passage by the heading change SUMO logged over its visible part (see
:func:`passage_turning`, :func:`_turns_by_angle`); ``ignore`` / ``turn`` / ``keep_lane`` follow SUMO's
connection codes ('l' / 'r' turns, 't' U-turns, partial 'L' / 'R' as named). GT turn events cover
only the junction-lane part of a turn. Maneuver and stationary events shorter than
``gt_min_boundary_frames`` that touch the start or end of the track (too little trajectory to
judge) become IGNORE, like unclear turns: "don't care" frames. With
``gt_ignore_unfinished_turns``, so do turn / U-turn events the agent does not finish inside its
track (it waits in the junction until the window ends, or the window ends on the junction
lane): the labeler only sees the window, and what it shows there is no turn yet. With
``gt_ignore_lc_pieces``, the pieces of a lane-change span that a turn passage or a "don't care" frame cut off
the part holding SUMO's switch are "don't care" too (one maneuver is one GT event, not a lane change plus a
stub on the far side of a junction). A passage judged straight is keep lane under a lane change, like any
keep-lane frame (the priority above).

Event matching: an event is a maximal run of one class of one agent; with ``bridge_stationary``
STATIONARY frames inside a run of one maneuver class do not end it (a left turn with a stop for
oncoming traffic is one event). A predicted event is a true positive when it shares >=
``min_overlap_frames`` frames with a GT event of its class; a GT event is recalled when a
predicted event of its class shares that many frames with it. A predicted event that is not a
true positive and touches a GT "don't care" frame is not counted.

CLI: ``python -m arma.labels.validation [<split_dir> ...] [--kinds spider rand_wide grid_blocks roundabout | all]
[--networks N] [--duration S] [--root DIR] [--out report.json] [--config labels.yaml]``: one table per split or
generated network kind (:mod:`arma.labels.network_kinds`) and one over all of them, with the bad-input counts.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from arma.data.scene import HEADING, LENGTH, VX, VY, Scene, X, Y
from arma.labels.config import LabelConfig, label_config
from arma.labels.labeler import BAD_INPUT_KEYS, judged_frames, label_scene
from arma.labels.meta_action import META_ACTION_NAMES, NUM_META_ACTIONS, MetaAction
from arma.labels.runs import Runs, bridge, find_runs, paint, run_bounds
from arma.utils.errors import UserError

GT_KEYS = ("sumo_lane_id", "sumo_lc_event", "sumo_lc_maneuver", "sumo_conn_dir")
CONN_STRAIGHT, CONN_LEFT, CONN_RIGHT, CONN_TURNAROUND, CONN_PARTIAL_LEFT, CONN_PARTIAL_RIGHT = 1, 2, 3, 4, 5, 6
PARTIAL_TURN_RULES = ("angle", "ignore", "turn", "keep_lane")


def ground_truth_labels(scene: Scene, cfg: LabelConfig | Mapping[str, Any] | None = None) -> np.ndarray:
    """GT frame classes int8 [N, T] from ``scene.extras`` (see module docstring)."""
    val = label_config(cfg).validation
    if val.gt_partial_turn not in PARTIAL_TURN_RULES:
        raise UserError(f"labels.validation.gt_partial_turn={val.gt_partial_turn!r}, "
                        f"expected one of {PARTIAL_TURN_RULES}")
    missing = [k for k in ("sumo_conn_dir",) if k not in scene.extras]
    if missing or not ("sumo_lc_maneuver" in scene.extras or "sumo_lc_event" in scene.extras):
        raise KeyError(f"scene {scene.scenario_id!r}: extras lack SUMO ground truth "
                       f"(need sumo_conn_dir and sumo_lc_maneuver or sumo_lc_event)")
    judged = judged_frames(scene)  # [N, T]
    gt = np.full(judged.shape, MetaAction.KEEP_LANE, np.int8)
    lc_side, lc_dont_care = _lane_change_sides(scene, val.gt_lc_event_half_frames)
    gt[lc_side > 0] = MetaAction.LEFT_LANE_CHANGE
    gt[lc_side < 0] = MetaAction.RIGHT_LANE_CHANGE
    gt[lc_dont_care] = MetaAction.IGNORE
    conn = scene.extras["sumo_conn_dir"]  # [N, T]
    unclear = np.zeros(judged.shape, bool)  # turn frames whose class neither the code nor the angle settles
    if val.gt_partial_turn == "angle":
        turn_class, unclear = _turns_by_angle(scene, conn, judged, val)
        gt = np.where(turn_class != MetaAction.KEEP_LANE, turn_class, gt).astype(np.int8)
    else:
        if val.gt_partial_turn == "turn":
            gt[conn == CONN_PARTIAL_LEFT] = MetaAction.TURN_LEFT
            gt[conn == CONN_PARTIAL_RIGHT] = MetaAction.TURN_RIGHT
        gt[conn == CONN_LEFT] = MetaAction.TURN_LEFT
        gt[conn == CONN_RIGHT] = MetaAction.TURN_RIGHT
        gt[conn == CONN_TURNAROUND] = MetaAction.LEFT_U_TURN
        unclear = (val.gt_partial_turn == "ignore") & ((conn == CONN_PARTIAL_LEFT) | (conn == CONN_PARTIAL_RIGHT))
    speed = np.hypot(scene.agent_state[..., VX], scene.agent_state[..., VY])
    gt[speed < val.gt_stationary_speed] = MetaAction.STATIONARY
    gt[unclear] = MetaAction.IGNORE
    gt[~judged] = MetaAction.IGNORE
    if val.gt_ignore_lc_pieces:
        gt[_lane_change_pieces_without_switch(gt, scene.extras.get("sumo_lc_event"))] = MetaAction.IGNORE
    gt[_truncated_maneuvers(gt, judged, val.gt_min_boundary_frames)] = MetaAction.IGNORE
    if val.gt_ignore_unfinished_turns:
        gt[_unfinished_turns(gt)] = MetaAction.IGNORE
    return gt


def passage_turning(scene: Scene, conn: np.ndarray, judged: np.ndarray) -> tuple[Runs, np.ndarray]:
    """Junction passages (runs of one nonzero connection code, ``conn`` [N, T]) and the heading change SUMO logged
    over the visible part of each (rad, left positive, [R]): from the frame before the front bumper enters the
    junction lane until the rear leaves it (the box centre one body length past the front's exit; SUMO's heading
    points from the rear to the front bumper) or the track ends."""
    n, t = conn.shape
    heading = scene.agent_state[..., HEADING].astype(np.float64)
    xy = scene.agent_state[..., [X, Y]].astype(np.float64)  # [N, T, 2]
    both = judged[:, 1:] & judged[:, :-1]  # [N, T-1]
    step = np.where(both, (np.diff(heading, axis=1) + np.pi) % (2 * np.pi) - np.pi, 0.0)
    turned = np.concatenate([np.zeros((n, 1)), np.cumsum(step, axis=1)], axis=1)  # [N, T], unwrapped
    moved = np.where(both, np.hypot(*np.diff(xy, axis=1).transpose(2, 0, 1)), 0.0)
    path = np.concatenate([np.zeros((n, 1)), np.cumsum(moved, axis=1)], axis=1)  # [N, T], m
    _, seg_end = run_bounds(judged)
    runs = find_runs(np.where(judged, conn, 0))
    runs = Runs(*(a[runs.value != 0] for a in (runs.agent, runs.start, runs.end, runs.value)))
    agent, last = runs.agent, runs.end - 1
    length = scene.agent_state[agent, last, LENGTH].astype(np.float64)
    clear = np.array([np.searchsorted(path[a], path[a, e] + L, side="left")
                      for a, e, L in zip(agent.tolist(), last.tolist(), length.tolist(), strict=True)], np.int64)
    clear = np.minimum(clear.reshape(-1), seg_end[agent, last] - 1)
    prev = np.maximum(runs.start - 1, 0)
    first = np.where((runs.start > 0) & judged[agent, prev], prev, runs.start)
    return runs, turned[agent, clear] - turned[agent, first]


def _turns_by_angle(scene: Scene, conn: np.ndarray, judged: np.ndarray, val: Any) -> tuple[np.ndarray, np.ndarray]:
    """Turn classes of junction passages by the visible heading change (``gt_partial_turn: angle``).

    A turnaround ('t') is a U-turn when >= ``gt_uturn_min_deg`` of it is visible, else unclear; so is any passage
    reversing the heading to within the paper's alpha (>= ``gt_reversal_deg``: SUMO codes a connection onto an
    antiparallel edge that is not the road's own reverse 'l'). Any other passage
    is a turn (side by the sign) when it turns >= ``gt_turn_deg[1]``, keep lane below ``gt_turn_deg[0]`` and
    unclear in between, where SUMO codes connections of the same angle straight ('s') and partial turn ('L' / 'R')
    alike. Returns int8 [N, T] classes (KEEP_LANE off turns) and the unclear frames, bool [N, T].
    """
    runs, turning = passage_turning(scene, conn, judged)
    lo, hi = np.radians(val.gt_turn_deg[0]), np.radians(val.gt_turn_deg[1])
    angle = np.abs(turning)
    uturn = (runs.value == CONN_TURNAROUND) | (angle >= np.radians(val.gt_reversal_deg))  # SUMO may code one 'l'
    code = np.where(turning > 0, MetaAction.TURN_LEFT, MetaAction.TURN_RIGHT)
    code = np.where(uturn, MetaAction.LEFT_U_TURN, np.where(angle >= hi, code, MetaAction.KEEP_LANE))
    unsure = np.where(uturn, angle < np.radians(val.gt_uturn_min_deg), (angle >= lo) & (angle < hi))
    code = np.where(unsure, MetaAction.KEEP_LANE, code)
    shape = conn.shape
    out = np.full(shape, MetaAction.KEEP_LANE, np.int8)
    mask = paint(shape, runs.agent, runs.start, runs.end)
    for value in np.unique(code):
        pick = code == value
        out[paint(shape, runs.agent[pick], runs.start[pick], runs.end[pick])] = value
    unclear = paint(shape, runs.agent[unsure], runs.start[unsure], runs.end[unsure]) & mask
    return out, unclear


def _unfinished_turns(gt: np.ndarray) -> np.ndarray:
    """Turn / U-turn frames of junction passages the agent does not leave, moving, within its track. Bool [N, T]."""
    n, t = gt.shape
    out = np.zeros((n, t), bool)
    moving_after = np.zeros((n, t + 1), bool)  # [N, T+1], a judged, moving frame at or after t
    moving_after[:, :-1] = np.logical_or.accumulate(
        ((gt != MetaAction.STATIONARY) & (gt != MetaAction.IGNORE))[:, ::-1], axis=1)[:, ::-1]
    for code in (MetaAction.TURN_LEFT, MetaAction.TURN_RIGHT, MetaAction.LEFT_U_TURN, MetaAction.RIGHT_U_TURN):
        mask = bridge(gt == code, gt == MetaAction.STATIONARY)
        runs = find_runs(mask)
        open_end = runs.value & ~moving_after[runs.agent, runs.end]
        out |= np.repeat(open_end, runs.length).reshape(n, t) & (gt == code)
    return out


def _lane_change_pieces_without_switch(gt: np.ndarray, event: np.ndarray | None) -> np.ndarray:
    """Frames of lane-change runs of ``gt`` [N, T] holding no SUMO lane switch of their side (``event`` [N, T]):
    the pieces a turn passage or a "don't care" frame cut off the part of SUMO's maneuver span that holds the switch
    (the lateral drift on through a junction). Stops inside a run do not cut it. Bool [N, T]."""
    out = np.zeros(gt.shape, bool)
    if event is None:
        return out
    for code, side in ((MetaAction.LEFT_LANE_CHANGE, 1), (MetaAction.RIGHT_LANE_CHANGE, -1)):
        runs = find_runs(bridge(gt == code, gt == MetaAction.STATIONARY))
        switches = _cumsum_frames(event == side)  # [N, T+1]
        empty = runs.value & (switches[runs.agent, runs.end] == switches[runs.agent, runs.start])
        out |= np.repeat(empty, runs.length).reshape(gt.shape) & (gt == code)
    return out


def _truncated_maneuvers(gt: np.ndarray, judged: np.ndarray, min_frames: int) -> np.ndarray:
    """Frames of maneuver and stationary events shorter than ``min_frames`` that touch a judged track's end.
    Bool [N, T]."""
    runs = find_runs(gt)
    n, t = gt.shape
    before = np.where(runs.start > 0, judged[runs.agent, np.maximum(runs.start - 1, 0)], False)
    after = np.where(runs.end < t, judged[runs.agent, np.minimum(runs.end, t - 1)], False)
    event = (runs.value != MetaAction.KEEP_LANE) & (runs.value != MetaAction.IGNORE)  # maneuvers and stops
    cut = event & (runs.length < min_frames) & ~(before & after)
    return np.repeat(cut, runs.length).reshape(n, t)


def _lane_change_sides(scene: Scene, half: int) -> tuple[np.ndarray, np.ndarray]:
    """GT lane-change side (+1 left / -1 right / 0) and "don't care" frames, int8 and bool [N, T].

    A SUMO maneuver span counts when SUMO's lane switch (``sumo_lc_event``) lies inside it; spans
    without one (sublane shifts within a lane, or maneuvers whose switch lies outside the window)
    are "don't care". Switches outside every span get +-``half`` frames.
    """
    n, t = scene.agent_valid.shape
    maneuver = np.asarray(scene.extras.get("sumo_lc_maneuver", np.zeros((n, t), np.int8)), np.int8)
    event = scene.extras.get("sumo_lc_event")
    if event is None:
        return maneuver.copy(), np.zeros((n, t), bool)
    runs = find_runs(maneuver)
    switches = _cumsum_frames(event == maneuver)  # [N, T+1], counts switches on the span's own side
    has_switch = (runs.value != 0) & (switches[runs.agent, runs.end] > switches[runs.agent, runs.start])
    side = np.repeat(np.where(has_switch, runs.value, 0), runs.length).reshape(n, t).astype(np.int8)
    dont_care = np.repeat((runs.value != 0) & ~has_switch, runs.length).reshape(n, t)
    agent, frame = np.nonzero((event != 0) & (maneuver != event))
    for a, f in zip(agent.tolist(), frame.tolist(), strict=True):
        span = slice(max(f - half, 0), min(f + half + 1, t))
        side[a, span] = np.where(side[a, span] == 0, event[a, f], side[a, span])
        dont_care[a, span] = False
    return side, dont_care


def _cumsum_frames(mask: np.ndarray) -> np.ndarray:
    """Prefix counts of ``mask`` [N, T] along time, [N, T+1] (column 0 is zero)."""
    out = np.zeros((mask.shape[0], mask.shape[1] + 1), np.int64)
    out[:, 1:] = np.cumsum(mask, axis=1)
    return out


def _event_counts(pred: np.ndarray, gt: np.ndarray, min_overlap: int, bridge_stationary: bool) -> np.ndarray:
    """Per class: [predicted events, predicted TPs, GT events, recalled GT events], int64 [C, 4]."""
    out = np.zeros((NUM_META_ACTIONS, 4), np.int64)
    dont_care = _cumsum_frames(gt == MetaAction.IGNORE)  # [N, T+1]
    for c in range(NUM_META_ACTIONS):
        p, g = pred == c, gt == c  # [N, T]
        both = _cumsum_frames(p & g)
        for mask, labels, col in ((p, pred, 0), (g, gt, 2)):
            if bridge_stationary and c > MetaAction.KEEP_LANE:
                mask = bridge(mask, labels == MetaAction.STATIONARY)
            runs = find_runs(mask)
            agent, start, end = runs.agent[runs.value], runs.start[runs.value], runs.end[runs.value]
            hit = both[agent, end] - both[agent, start] >= min_overlap
            counted = hit | (dont_care[agent, end] == dont_care[agent, start])  # GT events always are
            out[c, col] += int(counted.sum())
            out[c, col + 1] += int(hit.sum())
    return out


def compare_labels(preds: Iterable[np.ndarray], gts: Iterable[np.ndarray], min_overlap: int = 1,
                   bridge_stationary: bool = True) -> dict[str, Any]:
    """Frame confusion (rows GT, columns predicted; frames IGNORE in either left out) and event P/R."""
    confusion = np.zeros((NUM_META_ACTIONS, NUM_META_ACTIONS), np.int64)
    events = np.zeros((NUM_META_ACTIONS, 4), np.int64)
    for pred, gt in zip(preds, gts, strict=True):
        keep = (pred != MetaAction.IGNORE) & (gt != MetaAction.IGNORE)
        confusion += np.bincount(gt[keep].astype(np.int64) * NUM_META_ACTIONS + pred[keep],
                                 minlength=NUM_META_ACTIONS ** 2).reshape(NUM_META_ACTIONS, NUM_META_ACTIONS)
        events += _event_counts(pred, gt, min_overlap, bridge_stationary)
    per_class = {}
    for c, name in enumerate(META_ACTION_NAMES):
        n_pred, tp, n_gt, recalled = (int(x) for x in events[c])
        per_class[name] = {
            "pred_events": n_pred, "gt_events": n_gt, "tp": tp, "recalled": recalled,
            "precision": tp / n_pred if n_pred else None, "recall": recalled / n_gt if n_gt else None,
        }
    frames = confusion.sum()
    return {"classes": list(META_ACTION_NAMES), "confusion": confusion.tolist(),
            "frame_accuracy": float(np.trace(confusion) / frames) if frames else None,
            "events": per_class, "min_overlap_frames": min_overlap, "bridge_stationary": bridge_stationary}


@dataclass
class _Collected:
    """Predicted and GT labels of the scenes scored so far, and the bad-input counts."""

    preds: list[np.ndarray]
    gts: list[np.ndarray]
    bad_input: dict[str, int]


def collect(scenes: Iterable[Scene], cfg: LabelConfig) -> _Collected:
    """Label ``scenes`` and build their ground truth; count scenes without lanes and unmatched vehicle frames."""
    out = _Collected([], [], dict.fromkeys(BAD_INPUT_KEYS, 0))
    for scene in scenes:
        result = label_scene(scene, cfg)
        out.preds.append(result.labels)
        out.gts.append(ground_truth_labels(scene, cfg))
        for key, value in result.counts().items():
            out.bad_input[key] += value
    return out


def summarize(part: _Collected, cfg: LabelConfig) -> dict[str, Any]:
    report = compare_labels(part.preds, part.gts, cfg.validation.min_overlap_frames, cfg.validation.bridge_stationary)
    report["scenes"] = len(part.preds)
    report["bad_input"] = dict(part.bad_input)
    return report


def compare(scenes: Iterable[Scene], cfg: LabelConfig | Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Label ``scenes`` and compare with their SUMO ground truth (see :func:`compare_labels`); ``bad_input`` counts
    scenes without lanes, vehicles with no lane within reach on any frame, and such vehicle frames."""
    cfg = label_config(cfg)
    return summarize(collect(scenes, cfg), cfg)


def format_report(report: dict[str, Any]) -> str:
    """Confusion matrix and event precision / recall table as text."""
    short = [n[:9] for n in report["classes"]]
    lines = [f"{report.get('scenes', '?')} scenes, frame accuracy "
             f"{report['frame_accuracy'] if report['frame_accuracy'] is None else round(report['frame_accuracy'], 4)}",
             "confusion (rows GT, columns predicted):", f"{'':>12}" + "".join(f"{n:>10}" for n in short)]
    for name, row in zip(short, report["confusion"], strict=True):
        lines.append(f"{name:>12}" + "".join(f"{v:>10}" for v in row))
    bridged = ", stops inside a maneuver bridged" if report["bridge_stationary"] else ""
    lines.append(f"events (match: overlap >= {report['min_overlap_frames']} frame(s){bridged}):")
    lines.append(f"{'class':>20}{'pred':>7}{'tp':>6}{'prec':>7}{'gt':>6}{'found':>7}{'recall':>8}")

    def fmt(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f}"

    for name, e in report["events"].items():
        lines.append(f"{name:>20}{e['pred_events']:>7}{e['tp']:>6}{fmt(e['precision']):>7}{e['gt_events']:>6}"
                     f"{e['recalled']:>7}{fmt(e['recall']):>8}")
    bad = report.get("bad_input")
    if bad:
        lines.append("bad input (labelled by kinematics only, no lane change): "
                     + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in bad.items()))
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    from arma.labels.network_kinds import KINDS

    parser = argparse.ArgumentParser(description="Frame-level meta-action labels vs SUMO ground truth.")
    parser.add_argument("split_dirs", nargs="*", help="prepared split folders, e.g. data/sumo/val")
    parser.add_argument("--kinds", nargs="+", choices=[*sorted(KINDS), "all"], default=[],
                        help="generate (or reuse) networks of these kinds under --root and score them too")
    parser.add_argument("--root", default="data-validation/kinds", help="folder of the generated kinds")
    parser.add_argument("--networks", type=int, default=2, help="networks per generated kind")
    parser.add_argument("--duration", type=float, default=300.0, help="s simulated per generated network")
    parser.add_argument("--seed", type=int, default=0, help="seed of the generated networks")
    parser.add_argument("--workers", type=int, default=1, help="processes generating networks")
    parser.add_argument("--out", help="write the reports as JSON here")
    parser.add_argument("--config", help="labels config yaml (default: the built-in defaults)")
    parser.add_argument("--limit", type=int, help="only the first N scenes of each split")
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Score every split (and generated kind); print one table each and, for several, one over all of them."""
    from omegaconf import OmegaConf

    from arma.data.split import iter_scenes
    from arma.labels.network_kinds import KINDS, generate_kind

    args = _parser().parse_args(argv)
    cfg = label_config(OmegaConf.to_container(OmegaConf.load(args.config)) if args.config else None)
    splits = {str(d): Path(d) for d in args.split_dirs}
    for kind in sorted(KINDS) if "all" in args.kinds else args.kinds:
        generate_kind(kind, Path(args.root) / kind, args.networks, args.seed, args.duration, args.workers)
        splits[kind] = Path(args.root) / kind
    if not splits:
        raise SystemExit("nothing to score: give split folders and/or --kinds")
    reports: dict[str, Any] = {}
    preds: list[np.ndarray] = []
    gts: list[np.ndarray] = []
    for name, path in splits.items():
        scenes = iter_scenes(path)
        if args.limit is not None:
            scenes = (sc for _, sc in zip(range(args.limit), scenes, strict=False))
        part = collect(scenes, cfg)
        reports[name] = summarize(part, cfg)
        preds += part.preds
        gts += part.gts
        print(f"== {name}\n{format_report(reports[name])}")
    if len(splits) > 1:
        overall = _Collected([], [], {})
        for name in splits:
            for key, value in reports[name]["bad_input"].items():
                overall.bad_input[key] = overall.bad_input.get(key, 0) + value
        overall.preds, overall.gts = preds, gts
        reports["overall"] = summarize(overall, cfg)
        reports["overall"]["scenes"] = sum(reports[n]["scenes"] for n in splits)
        print(f"== overall\n{format_report(reports['overall'])}")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(reports, indent=2))
    return reports


if __name__ == "__main__":
    main()
