"""Enum codes of the canonical Scene, transcribed from the WOMD Scenario proto.

Agent types and signal states are the proto's own numbers. Map features of all
kinds share one ``map_type`` code, the unified numbering used by Waymax:
lane types keep their proto number (0-3), road lines are ``5 + RoadLineType``,
road edges ``14 + RoadEdgeType``, then stop sign, crosswalk, speed bump and
driveway.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class AgentType(IntEnum):
    """``Track.ObjectType``."""

    UNSET = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    CYCLIST = 3
    OTHER = 4


class MapType(IntEnum):
    """One code per map feature kind and subtype."""

    LANE_UNDEFINED = 0
    LANE_FREEWAY = 1
    LANE_SURFACE_STREET = 2
    LANE_BIKE_LANE = 3
    ROAD_LINE_UNKNOWN = 5
    ROAD_LINE_BROKEN_SINGLE_WHITE = 6
    ROAD_LINE_SOLID_SINGLE_WHITE = 7
    ROAD_LINE_SOLID_DOUBLE_WHITE = 8
    ROAD_LINE_BROKEN_SINGLE_YELLOW = 9
    ROAD_LINE_BROKEN_DOUBLE_YELLOW = 10
    ROAD_LINE_SOLID_SINGLE_YELLOW = 11
    ROAD_LINE_SOLID_DOUBLE_YELLOW = 12
    ROAD_LINE_PASSING_DOUBLE_YELLOW = 13
    ROAD_EDGE_UNKNOWN = 14
    ROAD_EDGE_BOUNDARY = 15
    ROAD_EDGE_MEDIAN = 16
    STOP_SIGN = 17
    CROSSWALK = 18
    SPEED_BUMP = 19
    DRIVEWAY = 20


ROAD_LINE_OFFSET = 5
ROAD_EDGE_OFFSET = 14
LANE_TYPES = frozenset({MapType.LANE_UNDEFINED, MapType.LANE_FREEWAY, MapType.LANE_SURFACE_STREET,
                        MapType.LANE_BIKE_LANE})
ROAD_LINE_TYPES = frozenset(t for t in MapType if 5 <= t <= 13)
ROAD_EDGE_TYPES = frozenset(t for t in MapType if 14 <= t <= 16)
POLYGON_TYPES = frozenset({MapType.CROSSWALK, MapType.SPEED_BUMP, MapType.DRIVEWAY})


class SignalState(IntEnum):
    """``TrafficSignalLaneState.State``."""

    UNKNOWN = 0
    ARROW_STOP = 1
    ARROW_CAUTION = 2
    ARROW_GO = 3
    STOP = 4
    CAUTION = 5
    GO = 6
    FLASHING_STOP = 7
    FLASHING_CAUTION = 8


def is_lane(map_type: np.ndarray) -> np.ndarray:
    """Boolean mask of lane-centerline features. ``map_type``: int [K]."""
    return (map_type >= 0) & (map_type <= 3)


def is_road_edge(map_type: np.ndarray) -> np.ndarray:
    """Boolean mask of road-edge features. ``map_type``: int [K]."""
    return (map_type >= 14) & (map_type <= 16)


def is_road_line(map_type: np.ndarray) -> np.ndarray:
    """Boolean mask of painted road-line features. ``map_type``: int [K]."""
    return (map_type >= 5) & (map_type <= 13)
