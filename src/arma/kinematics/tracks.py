"""Agent tracks in the form the action inference reads: (x, y), heading, speed, validity, type.

:class:`AgentTracks` holds arrays with any leading shape ``[...]`` (one scene:
``[N]``; a padded batch of scenes: ``[B, N]``) followed by the time axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from arma.data.scene import HEADING, VX, VY, Scene, X, Y


@dataclass
class AgentTracks:
    """Logged kinematics; values at invalid frames are ignored."""

    position: np.ndarray  # float64 [..., T, 2]
    heading: np.ndarray  # float64 [..., T]
    speed: np.ndarray  # float64 [..., T]
    valid: np.ndarray  # bool [..., T]
    agent_type: np.ndarray  # int64 [...]

    @property
    def lead_shape(self) -> tuple[int, ...]:
        return tuple(self.valid.shape[:-1])

    @property
    def num_steps(self) -> int:
        return int(self.valid.shape[-1])

    @classmethod
    def from_scene(cls, scene: Scene) -> AgentTracks:
        """Tracks [N, T] of one scene."""
        s = scene.agent_state.astype(np.float64)  # [N, T, 9]
        return cls(position=s[..., [X, Y]], heading=s[..., HEADING], speed=np.hypot(s[..., VX], s[..., VY]),
                   valid=scene.agent_valid.astype(bool), agent_type=scene.agent_type.astype(np.int64))

    @classmethod
    def from_scenes(cls, scenes: Sequence[Scene]) -> AgentTracks:
        """Tracks [B, N_max, T] of several scenes with equal T, padded with invalid agents."""
        parts = [cls.from_scene(s) for s in scenes]
        steps = {p.num_steps for p in parts}
        if len(steps) != 1:
            raise ValueError(f"scenes of a batch need the same number of frames, got {sorted(steps)}")
        n_max = max(p.valid.shape[0] for p in parts)

        def pad(a: np.ndarray) -> np.ndarray:
            return np.pad(a, [(0, n_max - a.shape[0])] + [(0, 0)] * (a.ndim - 1))

        return cls(position=np.stack([pad(p.position) for p in parts]),
                   heading=np.stack([pad(p.heading) for p in parts]),
                   speed=np.stack([pad(p.speed) for p in parts]),
                   valid=np.stack([pad(p.valid) for p in parts]),
                   agent_type=np.stack([pad(p.agent_type) for p in parts]))

    def flat(self) -> AgentTracks:
        """The same tracks with the leading dims flattened to one row axis ``[R, T]``."""
        t = self.num_steps
        return AgentTracks(position=self.position.reshape(-1, t, 2).astype(np.float64),
                           heading=self.heading.reshape(-1, t).astype(np.float64),
                           speed=self.speed.reshape(-1, t).astype(np.float64),
                           valid=self.valid.reshape(-1, t).astype(bool),
                           agent_type=self.agent_type.reshape(-1).astype(np.int64))


def as_tracks(source: Scene | Sequence[Scene] | AgentTracks) -> AgentTracks:
    """Tracks of a Scene ([N, T]), a list of Scenes ([B, N_max, T]) or tracks as they are."""
    if isinstance(source, AgentTracks):
        return source
    if isinstance(source, Scene):
        return AgentTracks.from_scene(source)
    return AgentTracks.from_scenes(list(source))
