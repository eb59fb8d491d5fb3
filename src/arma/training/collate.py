"""Cached samples → one padded batch: model inputs (:class:`ModelBatch`) plus targets."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from arma.models.batch import ModelBatch

IGNORE = -1


@dataclass
class TrainBatch:
    """Inputs and targets of B scenes padded to N agents and K map tokens."""

    inputs: ModelBatch
    tokens: Tensor  # [B, N, T] long, control tokens (-1 ignore)
    meta_action: Tensor  # [B, N, T] long, frame-level meta-actions (-1 ignore)
    long_label: Tensor  # [B, N] long, long-interval label (-1 ignore)
    log_state: Tensor  # [B, N, T, 5] logged x, y, heading, vx, vy
    log_valid: Tensor  # [B, N, T] bool
    agent_sim: Tensor  # [B, N] bool, simulated in rollouts (valid at the current frame)
    predict_mask: Tensor  # [B, N] bool, tracks to predict
    ego_index: Tensor  # [B] long
    current_index: int
    scenario_id: list[str]
    env: Tensor | None = None  # [B, N, T, D] T_env read from a T_env cache (training.env_cache), else None

    def to(self, device: torch.device | str) -> TrainBatch:
        moved = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name, value in moved.items():
            if isinstance(value, (Tensor, ModelBatch)):
                moved[name] = value.to(device)
        return TrainBatch(**moved)

    @property
    def batch_size(self) -> int:
        return self.tokens.shape[0]


def _pad(arrays: Sequence[np.ndarray], fill: float | int | bool, dtype: torch.dtype) -> Tensor:
    """Stack arrays differing in their first dim, padding it with ``fill``. → [B, max, ...]."""
    n = max(a.shape[0] for a in arrays)
    out = np.full((len(arrays), n, *arrays[0].shape[1:]), fill, dtype=arrays[0].dtype)
    for b, a in enumerate(arrays):
        out[b, :a.shape[0]] = a
    return torch.from_numpy(out).to(dtype)


def _pad_last(arrays: Sequence[np.ndarray], fill: int, dtype: torch.dtype) -> Tensor:
    """Stack [T, K_b] arrays padding K. → [B, T, max K]."""
    return _pad([a.T for a in arrays], fill, dtype).transpose(1, 2).contiguous()


def collate_samples(samples: Sequence[dict[str, np.ndarray]]) -> TrainBatch:
    """Pad and stack cached samples (see :mod:`arma.preprocess.sample`)."""
    currents = {int(s["current_index"]) for s in samples}
    if len(currents) != 1:
        raise ValueError(f"samples of one batch disagree on the current frame: {sorted(currents)}")
    get = lambda key: [s[key] for s in samples]  # noqa: E731
    inputs = ModelBatch(
        agent_state=_pad(get("recon_state"), 0.0, torch.float32),
        agent_size=_pad(get("agent_size"), 0.0, torch.float32),
        agent_type=_pad(get("agent_type"), 0, torch.long),
        agent_valid=_pad(get("recon_valid"), False, torch.bool),
        agent_mask=_pad([np.ones(s["agent_type"].shape[0], bool) for s in samples], False, torch.bool),
        map_points=_pad(get("map_points"), 0.0, torch.float32),
        map_pose=_pad(get("map_pose"), 0.0, torch.float32),
        map_type=_pad(get("map_type"), 0, torch.long),
        map_attr=_pad(get("map_attr"), 0.0, torch.float32),
        map_mask=_pad([np.ones(s["map_type"].shape[0], bool) for s in samples], False, torch.bool),
        map_signal=_pad_last(get("map_signal"), 0, torch.long),
    )
    return TrainBatch(
        inputs=inputs,
        tokens=_pad(get("tokens"), IGNORE, torch.long),
        meta_action=_pad(get("meta_action"), IGNORE, torch.long),
        long_label=_pad(get("long_label"), IGNORE, torch.long),
        log_state=_pad(get("log_state"), 0.0, torch.float32),
        log_valid=_pad(get("agent_valid"), False, torch.bool),
        agent_sim=_pad(get("agent_sim"), False, torch.bool),
        predict_mask=_pad(get("predict_mask"), False, torch.bool),
        ego_index=torch.tensor([int(s["ego_index"]) for s in samples], dtype=torch.long),
        current_index=currents.pop(),
        scenario_id=[str(s["scenario_id"]) for s in samples],
        env=_pad(get("env"), 0.0, torch.float32) if all("env" in s for s in samples) else None,
    )
