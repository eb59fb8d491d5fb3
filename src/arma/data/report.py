"""Markdown tables of a prepared dataset: split summaries, and what the egos' futures look like per category.

``python -m arma.data.report data/sumo`` (``--futures val`` adds the ego-future table of the val split)
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from arma.data.scene import CURRENT_INDEX, HEADING, Scene, X, Y
from arma.data.split import iter_scenes
from arma.data.sumo.convert import STATIONARY_PATH_M as STILL_M
from arma.utils.errors import MissingInputError

TURN_DEG = 45.0  # half an ordinary junction turn
U_TURN_DEG = 150.0  # most of a half circle
LATERAL_M = 1.75  # m, half a lane width (the labeler's d_min)


def dataset_table(dataset_dir: str | Path) -> str:
    """Scenes, shards, generation time and ego maneuver counts per split."""
    summaries = {p.parent.name: json.loads(p.read_text()) for p in sorted(Path(dataset_dir).glob("*/summary.json"))}
    if not summaries:
        raise MissingInputError(f"{dataset_dir}: no <split>/summary.json (run `python prepare.py` first)")
    maneuvers = sorted({m for s in summaries.values() for m in s.get("maneuvers", {})})
    head = ["split", "scenes", "shards", "agents/scene", "seconds", "scenes/s", "cache s", *maneuvers]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for split, s in summaries.items():
        cells = [split, s["scenes"], s["shards"], s.get("agents_per_scene", ""), s["seconds"],
                 s.get("scenes_per_second") or "reused", s.get("cache", {}).get("seconds", "-"),
                 *(s.get("maneuvers", {}).get(m, 0) for m in maneuvers)]
        rows.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(rows)


def future_lateral_shift(scene: Scene, agent: int) -> float:
    """Net sideways motion (m, left positive) of ``agent`` from the current frame to the end: each step's
    displacement across the lane it starts on (tangent of the lane's nearest segment), summed over the steps that
    start on a lane outside junctions (``sumo_lane_id`` and ``sumo_conn_dir``)."""
    lanes, conn = scene.extras["sumo_lane_id"][agent], scene.extras["sumo_conn_dir"][agent]
    xy = scene.agent_state[agent, :, X:Y + 1].astype(np.float64)
    feature = {int(m): k for k, m in enumerate(scene.map_id.tolist())}
    total = 0.0
    for t in range(scene.current_index, scene.num_steps - 1):
        if lanes[t] < 0 or conn[t] != 0 or not scene.agent_valid[agent, t:t + 2].all():
            continue
        line = scene.polyline(feature[int(lanes[t])])[:, :2].astype(np.float64)
        if line.shape[0] < 2:
            continue
        k = min(int(np.linalg.norm(line - xy[t], axis=1).argmin()), line.shape[0] - 2)
        tangent = (line[k + 1] - line[k]) / max(float(np.linalg.norm(line[k + 1] - line[k])), 1e-9)
        step = xy[t + 1] - xy[t]
        total += float(tangent[0] * step[1] - tangent[1] * step[0])
    return total


def ego_future(scene: Scene) -> dict[str, float | str]:
    """The ego's future (current frame to the end) measured from the scene arrays: its tag, path length (m), net
    heading change (deg, left positive) and net lateral shift (m, left positive; :func:`future_lateral_shift`)."""
    ego, t0 = scene.ego_index, scene.current_index
    s = scene.agent_state[ego, t0:].astype(np.float64)
    dh = np.diff(s[:, HEADING])
    return {"maneuver": str(scene.extras.get("sumo_ego_maneuver", "")),
            "path_m": float(np.linalg.norm(np.diff(s[:, X:Y + 1], axis=0), axis=1).sum()),
            "heading_deg": float(np.degrees(((dh + np.pi) % (2 * np.pi) - np.pi).sum())),
            "lateral_m": future_lateral_shift(scene, ego) if "sumo_lane_id" in scene.extras else 0.0}


def ego_future_table(scenes: Iterable[Scene]) -> str:
    """Per ego category: count, share travelling < STILL_M, share turning > TURN_DEG / U_TURN_DEG (net heading
    change) and share shifting > LATERAL_M sideways, all over the future."""
    rows: dict[str, list[dict[str, float | str]]] = {}
    for scene in scenes:
        f = ego_future(scene)
        rows.setdefault(str(f["maneuver"]), []).append(f)
    head = ["ego maneuver", "egos", f"path < {STILL_M:g} m", f"abs turn > {TURN_DEG:g}°",
            f"abs turn > {U_TURN_DEG:g}°", f"abs lateral > {LATERAL_M:g} m"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cat in sorted(rows):
        fs = rows[cat]
        path = np.array([f["path_m"] for f in fs])
        turn = np.abs([f["heading_deg"] for f in fs])
        lateral = np.abs([f["lateral_m"] for f in fs])
        shares = [np.mean(path < STILL_M), np.mean(turn > TURN_DEG), np.mean(turn > U_TURN_DEG),
                  np.mean(lateral > LATERAL_M)]
        out.append("| " + " | ".join([cat, str(len(fs)), *(f"{x:.0%}" for x in shares)]) + " |")
    return "\n".join(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dataset_dir")
    p.add_argument("--futures", nargs="*", default=[], metavar="SPLIT",
                   help="also print the ego-future table of these splits (reads every scene)")
    args = p.parse_args()
    print(dataset_table(args.dataset_dir))
    for split in args.futures:
        print(f"\nEgo futures, {split} (frames {CURRENT_INDEX}..end):\n")
        print(ego_future_table(iter_scenes(Path(args.dataset_dir) / split)))


if __name__ == "__main__":
    main()
