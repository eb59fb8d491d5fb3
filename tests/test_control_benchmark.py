"""The control side of the decision benchmark on hand-made scenes: the onset rule of the v2 list, the momentum
extrapolations, the counterfactual targets the map allows, the injection-gain arithmetic and the list versions."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch

from arma.data.scene import HEADING, VX, VY, Scene, X, Y
from arma.evaluation.counterfactuals import CounterfactualRule, counterfactual_targets, lane_turn_deg
from arma.evaluation.decision_list import LIST_FORMAT, read_list, sumo_confirms
from arma.evaluation.decision_onset import OnsetRule, ego_lane, maneuver_onset, momentum_labels, onset_rejection
from arma.kinematics.extrapolate import constant_turn_rate, momentum_yaw_rate
from arma.labels import label_meta_actions
from arma.labels.config import label_config
from arma.labels.meta_action import MetaAction as M
from arma.labels.synthetic import LC_FRAMES, maneuver_scene
from arma.metrics.decision import DecisionFollowing, held_frames

KL, LLC, RLC, TL, TR = (int(c) for c in (M.KEEP_LANE, M.LEFT_LANE_CHANGE, M.RIGHT_LANE_CHANGE, M.TURN_LEFT,
                                          M.TURN_RIGHT))
CFG = label_config(None)
RULE = OnsetRule(onset_margin_s=0.5, max_lane_offset_m=0.5, max_lane_heading_deg=5.0)


def _as_ego(scene: Scene, agent: int, current: int = 10) -> Scene:
    return dataclasses.replace(scene, ego_index=agent, current_index=current)


def _rejection(scene: Scene, target: int) -> str | None:
    labels = label_meta_actions(scene, CFG)
    return onset_rejection(scene, labels, target, RULE, ego_lane(scene, CFG), 0.1, momentum_labels(scene, CFG, 0.1))


@pytest.fixture(scope="module")
def scene() -> Scene:
    return maneuver_scene()


def test_a_lane_change_counts_only_when_it_starts_after_the_margin(scene: Scene) -> None:
    start = LC_FRAMES[0]  # the left lane change of agent 1 starts at this frame (labeler and SUMO truth)
    assert _rejection(_as_ego(scene, 1, start - 10), LLC) is None  # starts 1 s after the current frame: kept
    assert _rejection(_as_ego(scene, 1, start + 2), LLC) == "early_onset"  # already under way
    assert _rejection(_as_ego(scene, 1, start - 3), LLC) == "early_onset"  # 0.3 s later: inside the 0.5 s margin
    assert _rejection(_as_ego(scene, 2, start - 10), RLC) is None  # the right lane change of agent 2
    assert _rejection(_as_ego(scene, 0), KL) is None  # keep lane is never filtered


def test_the_ego_must_drive_along_its_lane_at_the_current_frame(scene: Scene) -> None:
    state = scene.agent_state.copy()
    state[1, 10, Y] += 0.8  # 0.8 m off the centreline of A0 (still bound to it)
    assert _rejection(dataclasses.replace(_as_ego(scene, 1), agent_state=state), LLC) == "off_center"
    state = scene.agent_state.copy()
    state[1, 10, HEADING] = np.radians(8.0)  # 8 degrees across the lane
    assert _rejection(dataclasses.replace(_as_ego(scene, 1), agent_state=state), LLC) == "misaligned"


def test_a_target_the_momentum_performs_is_rejected(scene: Scene) -> None:
    """A car heading 4 degrees left along a straight lane, lateral offset 0: aligned enough for the bounds, but
    driving on straight for 8 s carries it into the left lane, a lane change nobody asked for."""
    state = scene.agent_state.copy()
    heading = np.radians(4.0)
    state[1, 9:11, HEADING] = heading
    state[1, 9:11, VX], state[1, 9:11, VY] = 12.0 * np.cos(heading), 12.0 * np.sin(heading)
    tilted = dataclasses.replace(_as_ego(scene, 1), agent_state=state)
    assert ego_lane(tilted, CFG).heading_deg == pytest.approx(4.0, abs=0.01)
    straight = momentum_labels(tilted, CFG, 0.1)[0]
    assert (straight == LLC).any()
    assert _rejection(tilted, LLC) == "momentum_performs"
    assert not (momentum_labels(_as_ego(scene, 1), CFG, 0.1) == LLC).any()  # aligned: momentum keeps its lane
    first = momentum_labels(_as_ego(scene, 0, 0), CFG, 0.1)  # no previous frame: both rows go straight on
    assert first.shape == (2, scene.num_steps - 1) and (first[0] == first[1]).all()


def test_momentum_extrapolations_follow_their_definition() -> None:
    state = torch.tensor([[0.0, 0.0, 0.0, 10.0]], dtype=torch.float64)  # x, y, θ, v
    straight = constant_turn_rate(state, torch.zeros(1, dtype=torch.float64), 80, 0.1)
    assert torch.allclose(straight[0, :, 0], 10.0 * 0.1 * torch.arange(1, 81, dtype=torch.float64))
    assert torch.all(straight[0, :, 1:3] == 0) and torch.all(straight[0, :, 3] == 10.0)
    yaw = momentum_yaw_rate(torch.tensor([0.0, 0.0, np.pi - 0.01, 5.0]), torch.tensor([0.0, 0.0, -np.pi + 0.01, 5.0]),
                            0.1)
    assert yaw.item() == pytest.approx(0.2)  # across the ±π wrap
    circle = constant_turn_rate(state, torch.tensor([0.5], dtype=torch.float64), 80, 0.1)[0]  # radius v / ω = 20 m
    assert torch.allclose(torch.hypot(circle[:, 0], circle[:, 1] - 20.0), torch.full((80,), 20.0,
                                                                                       dtype=torch.float64))
    assert circle[-1, 2].item() == pytest.approx(((0.5 * 8.0 + np.pi) % (2 * np.pi)) - np.pi)


def _shifted(scene: Scene, agent: int, dx: float) -> Scene:
    state = scene.agent_state.copy()
    state[agent, :, X] += dx
    return dataclasses.replace(scene, agent_state=state, ego_index=agent)


def test_counterfactual_targets_only_where_the_map_has_them(scene: Scene) -> None:
    rule = CounterfactualRule()
    near = _shifted(scene, 0, 110.0)  # keep-lane car on the right lane A0, 40 m before the junction at 10 m/s
    lane = ego_lane(near, CFG)
    found, refused = counterfactual_targets(near, KL, lane.row, rule)
    assert sorted(cf.target for cf in found) == [LLC, TR]  # A1 beside it, the right-turn lane J_R ahead
    assert sorted(cls for cls, _ in refused) == [RLC, TL]  # no lane to the right, the left turn leaves from A1
    assert "turns -86 deg, 30 m ahead" in next(cf.how for cf in found if cf.target == TR)  # chord of the arc
    far = _shifted(scene, 0, 0.0)  # 150 m before the junction: 80 m of reach do not get there
    found, refused = counterfactual_targets(far, KL, ego_lane(far, CFG).row, rule)
    assert [cf.target for cf in found] == [LLC] and TR in [cls for cls, _ in refused]
    short = _shifted(scene, 0, 125.0)  # 25 m of A0 left: too short for a lane change
    found, refused = counterfactual_targets(short, KL, ego_lane(short, CFG).row, rule)
    assert LLC not in [cf.target for cf in found] and (LLC, "lane ends too soon") in refused
    left = _shifted(scene, 8, 150.0)  # the car on A1 (15 m/s), 35 m before the junction: no left lane
    found, refused = counterfactual_targets(left, LLC, ego_lane(left, CFG).row, rule)
    assert sorted(cf.target for cf in found) == [KL, RLC, TL]  # straight on J_S1, A0 to the right, J_L
    assert lane_turn_deg(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])) == pytest.approx(90.0)


def test_injection_gain_and_causes_arithmetic() -> None:
    metric = DecisionFollowing()
    # two left-lane-change scenes of 10 samples: 8 and 6 follow with the injection, 3 and 1 without;
    # a counterfactual turn-left scene: 5 follow injected, 0 without
    metric.update(torch.tensor([LLC, LLC, TL]), torch.tensor([8, 6, 5]), torch.tensor([7, 6, 2]),
                  torch.tensor([10, 10, 10]), torch.tensor([[1, 0, 0, 0], [0, 2, 1, 0], [3, 3, 0, 1]]),
                  torch.tensor([3, 1, 0]), torch.tensor([False, False, True]))
    out = {k: float(v) for k, v in metric.compute().items()}
    assert out["sample_follow_rate/left_lane_change"] == pytest.approx(0.7)
    assert out["free_follow_rate/left_lane_change"] == pytest.approx(0.2)
    assert out["injection_gain/left_lane_change"] == pytest.approx(0.5)
    assert out["recall"] == 0.0 and out["precision"] == pytest.approx((0.7 + 0.6) / 2)
    assert out["offroad_rate"] == pytest.approx(0.1) and out["other_maneuver_rate"] == pytest.approx(0.05)
    assert out["scenes"] == 2 and "turn_left" not in {k.split("/")[-1] for k in out if not k.startswith("counter")}
    assert out["counterfactual/sample_follow_rate/turn_left"] == pytest.approx(0.5)
    assert out["counterfactual/injection_gain"] == pytest.approx(0.5)
    assert out["counterfactual/collision_rate"] == pytest.approx(0.3)
    unmeasured = DecisionFollowing()
    unmeasured.update(torch.tensor([KL]), torch.tensor([4]), torch.tensor([4]), torch.tensor([4]),
                      free_performed=torch.tensor([-1]))
    assert "injection_gain" not in unmeasured.compute()  # -1: no no-injection row was sampled


def test_target_held_frames() -> None:
    """How long the injected target stays the meta-action in force: the leading run of each sample, averaged per
    sample; a model without a meta-action input (-1) reports none."""
    meta = np.array([[LLC, LLC, LLC, KL, LLC],  # dropped after 3 frames (a later return does not count)
                     [LLC] * 5,  # held over the whole horizon
                     [KL, LLC, LLC, LLC, LLC]])  # never in force from the first frame
    assert held_frames(meta, LLC).tolist() == [3, 5, 0]
    assert held_frames(meta, KL).tolist() == [0, 0, 1]
    metric = DecisionFollowing()
    metric.update(torch.tensor([LLC, LLC, TL]), torch.tensor([2, 1, 0]), torch.tensor([2, 1, 0]),
                  torch.tensor([3, 2, 2]), held=torch.tensor([8, 10, -1]))
    out = {k: float(v) for k, v in metric.compute().items()}
    assert out["target_held_frames/left_lane_change"] == pytest.approx(18 / 5)
    assert out["target_held_frames"] == pytest.approx(18 / 5)  # the turn scene was not measured
    assert "target_held_frames/turn_left" not in out


def _list(path: Path, version: int, scenes: list[dict]) -> Path:
    path.write_text(json.dumps({"format": LIST_FORMAT, "version": version, "scenes": scenes}))
    return path


def test_list_versions(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    scene = {"scenario_id": "s1", "target": "turn_left", "ego_id": 3}
    with caplog.at_level(logging.WARNING):
        old = read_list(_list(tmp_path / "v1.json", 1, [scene]))
    assert [c.target for c in old] == [TL] and old[0].counterfactuals == ()
    assert "version 1" in caplog.text and str(tmp_path / "v1.json") in caplog.text
    caplog.clear()
    new = read_list(_list(tmp_path / "v2.json", 2, [{**scene, "counterfactuals": [
        {"target": "keep_lane", "how": "straight lanes continue lane 7 over 80 m"}]}]))
    assert [(cf.target, cf.how) for cf in new[0].counterfactuals] == [(KL, "straight lanes continue lane 7 over 80 m")]
    assert "version" not in caplog.text
    with pytest.raises(ValueError, match=r"scenes\[0\]\.counterfactuals\[0\]\.target='u_turn'"):
        read_list(_list(tmp_path / "bad.json", 2, [{**scene, "counterfactuals": [{"target": "u_turn"}]}]))
    with pytest.raises(ValueError, match="version"):
        read_list(_list(tmp_path / "v9.json", 9, [scene]))


def test_committed_v2_list_holds_only_targets_the_momentum_does_not_perform() -> None:
    """The committed list's own record of the rule: every maneuver class admitted, what the onset rule cost."""
    doc = json.loads((Path(__file__).parents[1] / "lists" / "decision-sumo-val-v2.json").read_text())
    assert doc["version"] == 2 and doc["rules"]["onset"]["onset_margin_s"] == 0.5
    assert all(doc["counts"][c] > 0 for c in doc["counts"])
    assert any(k.startswith("onset_early_onset/") for k in doc["skipped"])
    assert any(k.startswith("onset_momentum_performs/") for k in doc["skipped"])
    assert sum(len(s["counterfactuals"]) for s in doc["scenes"]) == sum(doc["counterfactual_counts"].values()) > 0


def test_scenes_without_simulator_truth_are_mined_by_the_labeler_alone(scene: Scene) -> None:
    """A WOMD scene has no SUMO extras: nothing confirms or refutes its target (the list says ``labeler``), and the
    onset rule reads the labeler's frames alone (a lane change already under way is still rejected)."""
    bare = dataclasses.replace(scene, extras={})
    assert sumo_confirms(_as_ego(bare, 1), LLC) is None and sumo_confirms(_as_ego(scene, 1), LLC) is True
    labels = label_meta_actions(bare, CFG)
    assert maneuver_onset(_as_ego(bare, 1), labels, LLC) == int(np.flatnonzero(labels[1] == LLC)[0])
    assert _rejection(_as_ego(bare, 1, LC_FRAMES[0] - 10), LLC) is None
    assert _rejection(_as_ego(bare, 1, LC_FRAMES[0] + 5), LLC) == "early_onset"
