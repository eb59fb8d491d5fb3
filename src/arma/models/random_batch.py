"""Random, well-formed :class:`ModelBatch` scenes for tests and benchmarks (no data pipeline needed)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from arma.data.codes import AgentType, MapType, SignalState
from arma.models.batch import ModelBatch


@dataclass(frozen=True)
class RandomSceneSizes:
    """Shape and spread of a random scene."""

    scenes: int = 2  # B
    agents: int = 4  # N
    frames: int = 12  # T
    polylines: int = 6  # K
    points: int = 5  # P
    attr_dim: int = 2  # A
    extent: float = 40.0  # m, half-width of the square agents and polylines are drawn in
    max_speed: float = 15.0  # m/s
    segment: float = 2.0  # m between polyline points
    valid_share: float = 0.9  # chance an agent is valid at a frame


def random_batch(sizes: RandomSceneSizes, seed: int = 0) -> ModelBatch:
    """A padded batch with every agent / polyline real (masks True) and random validity."""
    g = torch.Generator().manual_seed(seed)
    b, n, t, k, p = sizes.scenes, sizes.agents, sizes.frames, sizes.polylines, sizes.points
    xy = (torch.rand(b, n, t, 2, generator=g) * 2 - 1) * sizes.extent
    heading = (torch.rand(b, n, t, 1, generator=g) * 2 - 1) * math.pi
    speed = torch.rand(b, n, t, 1, generator=g) * sizes.max_speed
    bend = (torch.rand(b, k, 1, generator=g) - 0.5) / p  # rad per point
    s = (torch.arange(p) - (p - 1) / 2) * sizes.segment  # [P], midpoint at 0
    points = torch.stack((s * torch.cos(bend * s), s * torch.sin(bend * s)), dim=-1)  # [B, K, P, 2]
    pose = torch.cat(((torch.rand(b, k, 2, generator=g) * 2 - 1) * sizes.extent,
                      (torch.rand(b, k, 1, generator=g) * 2 - 1) * math.pi), dim=-1)
    return ModelBatch(
        agent_state=torch.cat((xy, heading, speed), dim=-1),
        agent_size=torch.rand(b, n, 3, generator=g) * 4 + 0.5,
        agent_type=torch.randint(1, len(AgentType), (b, n), generator=g),
        agent_valid=torch.rand(b, n, t, generator=g) < sizes.valid_share,
        agent_mask=torch.ones(b, n, dtype=torch.bool),
        map_points=points,
        map_pose=pose,
        map_type=torch.randint(0, max(MapType) + 1, (b, k), generator=g),
        map_attr=torch.rand(b, k, sizes.attr_dim, generator=g),
        map_mask=torch.ones(b, k, dtype=torch.bool),
        map_signal=torch.randint(0, len(SignalState), (b, t, k), generator=g),
    )
