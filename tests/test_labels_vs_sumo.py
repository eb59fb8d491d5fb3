"""The labeler against the simulator's own ground truth on the tiny SUMO dataset."""

from __future__ import annotations

from pathlib import Path

import pytest

from arma.data import iter_scenes
from arma.labels.validation import compare

pytestmark = pytest.mark.slow


def test_labels_agree_with_sumo_ground_truth(sumo_tiny_root: Path) -> None:
    scenes = [s for split in ("train", "val", "test") for s in iter_scenes(sumo_tiny_root / "sumo_tiny" / split)]
    report = compare(scenes, None)
    events = report["events"]
    assert report["frame_accuracy"] > 0.9
    for cls in ("turn_left", "turn_right", "left_u_turn"):
        assert events[cls]["gt_events"] >= 3, cls
        assert events[cls]["precision"] >= 0.85 and events[cls]["recall"] >= 0.85, (cls, events[cls])
    lane_changes = [events[c] for c in ("left_lane_change", "right_lane_change")]
    gt = sum(e["gt_events"] for e in lane_changes)
    assert gt >= 3
    assert sum(e["tp"] for e in lane_changes) / sum(e["pred_events"] for e in lane_changes) >= 0.85
    assert sum(e["recalled"] for e in lane_changes) / gt >= 0.6
    assert events["stationary"]["recall"] > 0.9
