"""Physical sanity of tracks: position jumps, heading vs motion, vehicle box overlaps.

``python -m arma.data.sanity data/sumo/val`` prints the counts and rates as JSON.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from typing import Any

import numpy as np

from arma.data.codes import AgentType
from arma.data.scene import DT, HEADING, LENGTH, VX, VY, WIDTH, Scene, X, Y
from arma.data.split import iter_scenes
from arma.geometry.boxes import box_corners, boxes_overlap

JUMP_SLACK_SPEED = 1.0  # m/s added to the faster of two frames' speeds
JUMP_SLACK_DISTANCE = 0.05  # m
HEADING_MIN_SPEED = 3.0  # m/s: slower frames carry little heading information
HEADING_MAX_ERROR_DEG = 20.0
OVERLAP_FRAME_STRIDE = 10


def _scene_counts(scene: Scene) -> dict[str, int]:
    st, valid = scene.agent_state, scene.agent_valid
    pair = valid[:, 1:] & valid[:, :-1]  # [N, T-1]
    step = np.linalg.norm(np.diff(st[:, :, X:Y + 1], axis=1), axis=-1)
    speed = np.linalg.norm(st[:, :, VX:VY + 1], axis=-1)
    jump = pair & (step > (np.maximum(speed[:, 1:], speed[:, :-1]) + JUMP_SLACK_SPEED) * DT + JUMP_SLACK_DISTANCE)
    vehicle = (scene.agent_type == AgentType.VEHICLE)[:, None]
    # Inside junctions SUMO steers the front bumper along the turn, so in tight turns the box center's path
    # deviates from the heading by up to ~25 deg: frames on junction lanes are left out when known.
    conn = scene.extras.get("sumo_conn_dir")
    on_road = conn[:, :-1] == 0 if conn is not None else np.ones_like(pair)
    fast = pair & vehicle & on_road & (speed[:, :-1] > HEADING_MIN_SPEED)
    d = np.diff(st[:, :, X:Y + 1], axis=1)
    err = np.abs((np.arctan2(d[..., 1], d[..., 0]) - st[:, :-1, HEADING] + np.pi) % (2 * np.pi) - np.pi)
    overlaps = frames = 0
    veh = np.flatnonzero(scene.agent_type == AgentType.VEHICLE)
    for t in range(0, scene.num_steps, OVERLAP_FRAME_STRIDE):
        idx = veh[valid[veh, t]]
        corners = box_corners(*(st[idx, t, ch] for ch in (X, Y, HEADING, LENGTH, WIDTH)))
        overlaps += int(np.triu(boxes_overlap(corners[:, None], corners[None, :]), 1).sum())
        frames += idx.size
    return {"vehicle_pairs": int((pair & vehicle).sum()), "vehicle_jumps": int((jump & vehicle).sum()),
            "other_pairs": int((pair & ~vehicle).sum()), "other_jumps": int((jump & ~vehicle).sum()),
            "moving_vehicle_frames": int(fast.sum()),
            "heading_off": int((fast & (err > np.radians(HEADING_MAX_ERROR_DEG))).sum()),
            "overlap_agent_frames": frames, "overlaps": overlaps}


def track_sanity(scenes: Iterable[Scene]) -> dict[str, Any]:
    """Counts over all scenes plus the rates: jumps and overlaps per 1000, heading share off."""
    total: dict[str, int] = {}
    for scene in scenes:
        for k, v in _scene_counts(scene).items():
            total[k] = total.get(k, 0) + v
    per_1000 = lambda num, den: round(1000 * total[num] / max(total[den], 1), 3)  # noqa: E731
    return {**total,
            "vehicle_jumps_per_1000": per_1000("vehicle_jumps", "vehicle_pairs"),
            "other_jumps_per_1000": per_1000("other_jumps", "other_pairs"),
            "heading_off_share": round(total["heading_off"] / max(total["moving_vehicle_frames"], 1), 5),
            "overlaps_per_1000_agent_frames": per_1000("overlaps", "overlap_agent_frames")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("split_dir")
    print(json.dumps(track_sanity(iter_scenes(p.parse_args().split_dir)), indent=2))


if __name__ == "__main__":
    main()
