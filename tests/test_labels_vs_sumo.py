"""The labeler against the simulator's own ground truth on a larger tiny SUMO dataset."""

from __future__ import annotations

import pytest
from helpers import run_script

from arma.data import iter_scenes
from arma.labels.validation import compare

pytestmark = pytest.mark.slow
# 150 s simulated per split (vs 60 s), a window every 3 s with 4 egos: ~440 scenes, ~100+ lane changes per side.
LARGER_TINY = ("data.sim.duration=150", "data.window.stride=3", "data.window.egos_per_window=4")


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """`compare` over every split of `data=sumo_tiny` with the LARGER_TINY overrides, made by the real CLI."""
    data_dir = tmp_path_factory.mktemp("sumo-larger")
    run_script("prepare.py", "data=sumo_tiny", *LARGER_TINY, f"paths.data_dir={data_dir}",
               "preprocess.enabled=false", f"hydra.run.dir={data_dir}/hydra")
    return compare([s for split in ("train", "val", "test") for s in iter_scenes(data_dir / "sumo_tiny" / split)])


def test_labels_agree_with_sumo_ground_truth(report: dict) -> None:
    events = report["events"]
    assert report["scenes"] >= 300 and report["frame_accuracy"] > 0.9
    for cls in ("turn_left", "turn_right", "left_u_turn"):
        assert events[cls]["gt_events"] >= 50, cls
        assert events[cls]["precision"] >= 0.85 and events[cls]["recall"] >= 0.85, (cls, events[cls])
    for cls in ("left_lane_change", "right_lane_change"):
        assert events[cls]["gt_events"] >= 50, cls
        assert events[cls]["precision"] >= 0.85 and events[cls]["recall"] >= 0.8, (cls, events[cls])
    assert events["stationary"]["recall"] > 0.9
