"""Frame-level meta-action classes (paper App. C)."""

from __future__ import annotations

from enum import IntEnum


class MetaAction(IntEnum):
    """One class per frame; ``IGNORE`` (-1) marks frames that cannot be judged and is the loss ignore index."""

    IGNORE = -1
    STATIONARY = 0
    KEEP_LANE = 1
    LEFT_LANE_CHANGE = 2
    RIGHT_LANE_CHANGE = 3
    TURN_LEFT = 4
    TURN_RIGHT = 5
    LEFT_U_TURN = 6
    RIGHT_U_TURN = 7


NUM_META_ACTIONS = 8
META_ACTION_NAMES = tuple(MetaAction(c).name.lower() for c in range(NUM_META_ACTIONS))
