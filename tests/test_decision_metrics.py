"""Decision-following and intent metrics on hand-built cases whose answer is known, and their DDP sync."""

from __future__ import annotations

import os
import socket

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from arma.labels.meta_action import MetaAction as M
from arma.metrics.decision import DecisionFollowing, collides, feasible, other_maneuver, performs
from arma.metrics.intent import IntentMetric, confusion, maneuver_end, returns_to_keep_lane

KL, LLC, RLC, TL, ST = int(M.KEEP_LANE), int(M.LEFT_LANE_CHANGE), int(M.RIGHT_LANE_CHANGE), int(M.TURN_LEFT), \
    int(M.STATIONARY)


def test_performs_and_other_maneuvers() -> None:
    labels = np.array([[KL] * 5 + [LLC] * 10 + [KL] * 5,  # a left lane change
                       [KL] * 20,  # keeps its lane
                       [ST] * 8 + [KL] * 12,  # waits, then drives on: keeps its lane
                       [KL] * 10 + [ST] * 10,  # stops for good half-way: not keeping a lane
                       [KL] * 5 + [LLC] * 5 + [TL] * 10,  # lane change, then a turn
                       [ST] * 20])  # never moves: keep lane needs a keep-lane frame
    assert performs(labels, LLC).tolist() == [True, False, False, False, True, False]
    assert performs(labels, KL).tolist() == [False, True, True, False, False, False]
    assert other_maneuver(labels, LLC).tolist() == [False, False, False, False, True, False]
    assert other_maneuver(labels, KL).tolist() == [True, False, False, False, True, False]


def _boxes(x: np.ndarray, y: float = 0.0) -> np.ndarray:
    """Boxes 4.5 x 2 m heading +x along ``x`` [F] -> [F, 5]."""
    return np.stack([x, np.full_like(x, y), np.zeros_like(x), np.full_like(x, 4.5), np.full_like(x, 2.0)], axis=-1)


def test_collision_exactly_when_boxes_overlap_at_a_valid_frame() -> None:
    frames = np.arange(10.0)
    ego = _boxes(frames * 2.0)[None]  # [1, F, 5]: 0, 2, ..., 18 m
    ahead = _boxes(np.full(10, 30.0) - frames)[None, None]  # [1, 1, F, 5]: closes in, meets the ego at frame 9
    gaps = np.abs(ego[0, :, 0] - ahead[0, 0, :, 0])
    assert (gaps < 4.5).tolist() == [False] * 9 + [True]  # only the last frame overlaps
    valid = np.ones((1, 1, 10), bool)
    assert collides(ego, ahead, valid).tolist() == [True]
    valid[..., 9] = False  # the other car is gone when they would meet
    assert collides(ego, ahead, valid).tolist() == [False]
    beside = _boxes(frames * 2.0, y=2.1)[None, None]  # 10 cm gap to the side
    assert collides(ego, beside, np.ones((1, 1, 10), bool)).tolist() == [False]
    touching = _boxes(frames * 2.0, y=1.9)[None, None]
    assert collides(ego, touching, np.ones((1, 1, 10), bool)).tolist() == [True]


def test_feasibility_bounds() -> None:
    dt = 0.1
    speed = np.array([[10.0, 10.5, 11.0], [10.0, 10.7, 11.0], [10.0, 9.5, 9.0]])  # 5, 7 (too hard), -5 m/s^2
    heading = np.zeros_like(speed)
    assert feasible(speed, heading, dt, 6.0, 1.6).tolist() == [True, False, True]
    heading = np.array([[0.0, 0.15, 0.3], [0.0, 0.17, 0.34], [3.1, -3.13, -3.0]])  # 1.5, 1.7 rad/s, wrap at π
    assert feasible(np.full_like(speed, 10.0), heading, dt, 6.0, 1.6).tolist() == [True, False, True]


def test_decision_following_recall_precision_map() -> None:
    metric = DecisionFollowing()
    # scene 1: all 10 follow, 8 reasonable; scene 2: 9 follow, 9 reasonable; scene 3 (keep lane): 10 / 10
    metric.update(torch.tensor([LLC, LLC, KL]), torch.tensor([10, 9, 10]), torch.tensor([8, 9, 10]),
                  torch.tensor([10, 10, 10]))
    out = metric.compute()
    assert out["recall/left_lane_change"] == pytest.approx(0.5)
    assert out["precision/left_lane_change"] == pytest.approx(0.85)
    assert out["map/left_lane_change"] == pytest.approx((0.5 + 0.85) / 2)
    assert out["recall"] == pytest.approx(2 / 3) and out["precision"] == pytest.approx((0.8 + 0.9 + 1.0) / 3)
    assert out["map"] == pytest.approx((out["recall"] + out["precision"]) / 2)
    assert out["scenes"] == 3 and "recall/turn_right" not in out
    with pytest.raises(ValueError, match="not benchmark classes"):
        metric.update(torch.tensor([ST]), torch.tensor([1]), torch.tensor([1]), torch.tensor([1]))
    with pytest.raises(ValueError, match="reasonable <= performed"):
        metric.update(torch.tensor([KL]), torch.tensor([1]), torch.tensor([2]), torch.tensor([2]))


def test_intent_confusion_f1_and_return() -> None:
    target = np.array([[KL, KL, LLC, LLC, -1], [TL, TL, TL, KL, KL]])
    predicted = np.array([[KL, LLC, LLC, LLC, RLC], [TL, KL, TL, KL, KL]])
    cm = confusion(predicted, target)
    assert cm.sum() == 9 and cm[KL, KL] == 3 and cm[KL, LLC] == 1 and cm[TL, KL] == 1 and cm[RLC].sum() == 0
    metric = IntentMetric()
    metric.update(confusion=torch.tensor(cm, dtype=torch.float64))
    out = metric.compute()
    assert out["meta_acc"] == pytest.approx(7 / 9)
    assert out["meta_f1/keep_lane"] == pytest.approx(2 * 3 / (4 + 4))
    assert out["meta_f1/left_lane_change"] == pytest.approx(2 * 2 / (2 + 3))
    assert "meta_f1/right_lane_change" not in out  # no support
    labels = np.array([[KL] * 3 + [LLC] * 4 + [KL] * 13, [KL] * 10 + [LLC] * 10, [KL] * 20])
    end = maneuver_end(labels, LLC)
    assert end.tolist() == [6, -1, -1]  # ended at step 6; still under way at the end; never performed
    meta = np.full((3, 20), LLC)
    assert returns_to_keep_lane(meta, end, 5).tolist() == [False, False, False]
    meta[0, 11] = KL
    assert returns_to_keep_lane(meta, end, 5).tolist() == [True, False, False]
    assert returns_to_keep_lane(meta, end, 4).tolist() == [False, False, False]  # 5 steps after the end


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ddp_worker(rank: int, port: int, out: dict) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    decision, intent = DecisionFollowing(), IntentMetric()
    if rank == 0:
        decision.update(torch.tensor([LLC]), torch.tensor([10]), torch.tensor([8]), torch.tensor([10]))
        intent.update(confusion=torch.eye(8, dtype=torch.float64), finished=3, returned=1)
    else:
        decision.update(torch.tensor([LLC, KL]), torch.tensor([9, 10]), torch.tensor([9, 10]), torch.tensor([10, 10]))
        intent.update(confusion=torch.ones(8, 8, dtype=torch.float64), finished=1, returned=1)
    d, i = decision.compute(), intent.compute()
    out[rank] = (float(d["recall"]), float(d["precision"]), float(i["meta_acc"]), float(i["return_rate"]))
    dist.destroy_process_group()


@pytest.mark.slow
def test_metric_states_sync_across_processes() -> None:
    with mp.Manager() as manager:
        out = manager.dict()
        mp.spawn(_ddp_worker, args=(_free_port(), out), nprocs=2, join=True)
        results = dict(out)
    expected = (2 / 3, (0.8 + 0.9 + 1.0) / 3, 16 / 72, 2 / 4)  # the sums over both ranks
    for rank in (0, 1):
        assert results[rank] == pytest.approx(expected)
