"""Where each agent's meta-action comes from during a rollout."""

from __future__ import annotations

from enum import IntEnum


class MetaSource(IntEnum):
    """Per-agent switch: foundation only, user/ground-truth given per frame, or predicted and sampled."""

    NONE = 0
    GIVEN = 1
    PREDICTED = 2
