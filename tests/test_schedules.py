"""The warm-up + hold + cosine learning-rate schedule (``stage.scheduler``)."""

from __future__ import annotations

import math

import pytest
import torch

from arma.training.schedules import warmup_cosine, warmup_cosine_factor


def test_warmup_ramps_then_the_cosine_falls_to_its_floor() -> None:
    factors = [warmup_cosine_factor(step, 20, 4, 0.1) for step in range(25)]
    assert factors[:4] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert factors[4] == pytest.approx(1.0)
    assert factors[12] == pytest.approx(0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 0.5)))  # half-way: 0.55
    assert all(a >= b for a, b in zip(factors[4:-1], factors[5:], strict=True))
    assert factors[20:] == pytest.approx([0.1] * 5)


def test_a_hold_keeps_the_peak_then_the_cosine_spans_the_rest() -> None:
    factors = [warmup_cosine_factor(step, 20, 2, 0.0, hold_ratio=10 / 18) for step in range(21)]
    assert factors[:2] == pytest.approx([0.5, 1.0])
    assert factors[2:13] == pytest.approx([1.0] * 11)  # the hold, and the cosine's start
    assert factors[16] == pytest.approx(0.5)  # half-way through the 8 cosine steps
    assert factors[20] == pytest.approx(0.0)


def test_the_scheduler_sets_the_optimizer_lr_per_step() -> None:
    param = torch.nn.Parameter(torch.zeros(1))
    optimizer = torch.optim.SGD([param], lr=0.4)
    scheduler = warmup_cosine(optimizer, total_steps=3, warmup_steps=1, final_ratio=0.5)
    seen = []
    for _ in range(4):
        seen.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        scheduler.step()
    assert seen == pytest.approx([0.4, 0.4, 0.4 * 0.75, 0.2])


@pytest.mark.parametrize(("kwargs", "key"), [({"total_steps": None}, "total_steps"),
                                             ({"total_steps": 4, "warmup_steps": 4}, "warmup_steps"),
                                             ({"total_steps": 4, "final_ratio": 1.5}, "final_ratio"),
                                             ({"total_steps": 4, "hold_ratio": 1.0}, "hold_ratio")])
def test_bad_settings_name_the_key(kwargs: dict, key: str) -> None:
    optimizer = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=0.1)
    with pytest.raises(ValueError, match=rf"stage\.scheduler\.{key}="):
        warmup_cosine(optimizer, **kwargs)
