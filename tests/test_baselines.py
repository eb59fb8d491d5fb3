"""Trivial next-token baselines and displacement metrics on tracks whose answers are known."""

from __future__ import annotations

import numpy as np
import torch

from arma.kinematics import ActionVocab, VocabConfig, rollout
from arma.kinematics.baselines import constant_control_tokens, trivial_token_accuracy
from arma.metrics.displacement import constant_velocity, min_ade

DT = 0.1


def _sample(controls: torch.Tensor, vocab: ActionVocab) -> dict[str, np.ndarray]:
    """A one-agent cached sample driven by ``controls`` [T - 1, 2] (snapped to the grid)."""
    tokens = vocab.encode_controls(controls)  # [T - 1]
    snapped = vocab.decode_controls(tokens)
    states = rollout(torch.tensor([0.0, 0.0, 0.3, 8.0]), snapped, DT)  # [T - 1, 4]
    states = torch.cat((torch.tensor([[0.0, 0.0, 0.3, 8.0]]), states))
    return {"tokens": np.append(tokens.numpy(), -1)[None].astype(np.int16),
            "recon_state": states[None].numpy().astype(np.float32), "recon_valid": np.ones((1, len(states)), bool)}


def test_each_baseline_is_right_where_it_should_be() -> None:
    vocab = ActionVocab.from_config(VocabConfig())
    steady = _sample(torch.tensor([[1.0, 0.2]]).expand(30, 2), vocab)  # constant controls
    switching = _sample(torch.tensor([[1.0, 0.2], [-2.0, -0.3]]).repeat(15, 1), vocab)  # alternating
    acc = trivial_token_accuracy([steady], vocab, DT)
    assert acc["repeat_previous"] == 1.0 and acc["most_frequent"] == 1.0
    assert acc["constant_controls"] > 0.9  # the last two frames' controls are the control that drove them
    acc = trivial_token_accuracy([switching], vocab, DT)
    assert acc["repeat_previous"] == 0.0 and 0.45 < acc["most_frequent"] < 0.55
    tokens = constant_control_tokens(torch.from_numpy(steady["recon_state"]), torch.ones(1, 31, dtype=torch.bool),
                                     vocab, DT)
    assert tokens[0, 0] == -1 and (tokens[0, 2:] == int(steady["tokens"][0, 1])).float().mean() > 0.9


def test_min_ade_and_constant_velocity() -> None:
    target = constant_velocity(torch.zeros(2, 2), torch.tensor([[1.0, 0.0], [0.0, 2.0]]), frames=5, dt=1.0)
    assert torch.equal(target[1, -1], torch.tensor([0.0, 10.0]))
    pred = torch.stack((target + 3.0, target + torch.tensor([0.0, 1.0])))  # [R=2, N, F, 2]
    valid = torch.ones(2, 5, dtype=torch.bool)
    valid[1] = False
    ade = min_ade(pred, target, valid)
    assert ade[0] == 1.0 and torch.isnan(ade[1])
