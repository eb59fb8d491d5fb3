"""Trivial next-token predictors, the floor a trained model must clear: the most frequent token, the previous
frame's token, and the token of the acceleration and yaw rate seen over the last two frames."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import torch

from arma.kinematics.ctra import wrap_angle
from arma.kinematics.vocab import ActionVocab

BASELINES = ("most_frequent", "repeat_previous", "constant_controls")


@dataclass
class _Counts:
    hits: dict[str, int]
    total: int = 0


def constant_control_tokens(states: torch.Tensor, valid: torch.Tensor, vocab: ActionVocab, dt: float) -> torch.Tensor:
    """The token of (Δv/dt, Δθ/dt) between frames t-1 and t, as the prediction for frame t.

    states [N, T, 4] (x, y, θ, v), valid [N, T] -> [N, T] long (-1 where frame t-1 or t is invalid).
    """
    acc = (states[:, 1:, 3] - states[:, :-1, 3]) / dt  # [N, T-1]
    yaw = wrap_angle(states[:, 1:, 2] - states[:, :-1, 2]) / dt
    tokens = vocab.encode(acc, yaw)
    tokens = torch.where(valid[:, 1:] & valid[:, :-1], tokens, -1)
    return torch.cat((torch.full_like(tokens[:, :1], -1), tokens), dim=1)


def trivial_token_accuracy(samples: Iterable[Mapping[str, np.ndarray]], vocab: ActionVocab, dt: float,
                           most_frequent: int | None = None) -> dict[str, float]:
    """Accuracy of each trivial predictor over the (agent, frame) tokens of cached samples.

    ``most_frequent`` is the constant token to predict (default: the most frequent one of these samples). Every
    predictor is scored on the same targets: frames with a token and a previous frame with one.
    """
    samples = list(samples)
    if most_frequent is None:
        counts = np.bincount(np.concatenate([s["tokens"][s["tokens"] >= 0] for s in samples]), minlength=vocab.size)
        most_frequent = int(counts.argmax())
    tally = _Counts(hits=dict.fromkeys(BASELINES, 0))
    for s in samples:
        tokens = torch.from_numpy(s["tokens"].astype(np.int64))  # [N, T]
        previous = torch.cat((torch.full_like(tokens[:, :1], -1), tokens[:, :-1]), dim=1)
        constant = constant_control_tokens(torch.from_numpy(s["recon_state"]), torch.from_numpy(s["recon_valid"]),
                                           vocab, dt)
        scored = (tokens >= 0) & (previous >= 0)
        tally.total += int(scored.sum())
        tally.hits["most_frequent"] += int((tokens[scored] == most_frequent).sum())
        tally.hits["repeat_previous"] += int((tokens[scored] == previous[scored]).sum())
        tally.hits["constant_controls"] += int((tokens[scored] == constant[scored]).sum())
    return {name: hits / max(tally.total, 1) for name, hits in tally.hits.items()}
