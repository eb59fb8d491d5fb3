"""The padded tensor batch the model reads (one row per scene), with device moves and rollout helpers."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor

STATE_X, STATE_Y, STATE_HEADING, STATE_SPEED = 0, 1, 2, 3
POSE_DIMS = 3  # (x, y, θ)


@dataclass
class ModelBatch:
    """Model inputs of B scenes, padded to N agents, T frames, K polylines of P points.

    Agent states are reconstructed from control tokens, in the scene frame (m, rad, m/s);
    map points are in each polyline's own local frame, ``map_pose`` places that frame in the scene.
    """

    agent_state: Tensor  # [B, N, T, 4] (x, y, θ, v)
    agent_size: Tensor  # [B, N, 3] (length, width, height)
    agent_type: Tensor  # [B, N] long, AgentType code
    agent_valid: Tensor  # [B, N, T] bool
    agent_mask: Tensor  # [B, N] bool, False = padding
    map_points: Tensor  # [B, K, P, 2] local frame
    map_pose: Tensor  # [B, K, 3] (x, y, θ) of the local frame
    map_type: Tensor  # [B, K] long, unified map type code
    map_attr: Tensor  # [B, K, A]
    map_mask: Tensor  # [B, K] bool, False = padding
    map_signal: Tensor  # [B, T, K] long, signal state per frame (0 where none)

    @property
    def num_frames(self) -> int:
        """T, frames in the window."""
        return self.agent_state.shape[2]

    def to(self, device: torch.device | str) -> ModelBatch:
        """A copy with every tensor on ``device``."""
        return ModelBatch(**{f.name: getattr(self, f.name).to(device) for f in dataclasses.fields(self)})

    def cast(self, dtype: torch.dtype) -> ModelBatch:
        """A copy with the floating tensors in ``dtype`` (e.g. float64 for invariance tests)."""
        return ModelBatch(**{f.name: _cast(getattr(self, f.name), dtype) for f in dataclasses.fields(self)})

    def repeat_scenes(self, repeats: int) -> ModelBatch:
        """Each scene repeated ``repeats`` times in a row along B: [B, ...] -> [B * repeats, ...]."""
        return ModelBatch(**{f.name: getattr(self, f.name).repeat_interleave(repeats, dim=0)
                             for f in dataclasses.fields(self)})

    def head_frames(self, stop: int) -> ModelBatch:
        """A view of frames [0, stop) (agent states, validity, signals); the map is shared."""
        return dataclasses.replace(self, agent_state=self.agent_state[:, :, :stop],
                                   agent_valid=self.agent_valid[:, :, :stop], map_signal=self.map_signal[:, :stop])

    def agent_pose(self) -> Tensor:
        """[B, N, T, 3] (x, y, θ) of every agent at every frame."""
        return self.agent_state[..., :POSE_DIMS]

    def agent_keys(self) -> Tensor:
        """[B, N, T] bool: real agents valid at the frame (what attention may read)."""
        return self.agent_valid & self.agent_mask[:, :, None]


def _cast(x: Tensor, dtype: torch.dtype) -> Tensor:
    """``x`` in ``dtype`` if it is floating, unchanged otherwise."""
    return x.to(dtype) if x.is_floating_point() else x
