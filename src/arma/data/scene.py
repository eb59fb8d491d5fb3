"""The canonical scene: one schema for every data source (WOMD vocabulary).

A :class:`Scene` holds numpy arrays of one scenario: agent tracks ``[N, T]``,
the map as polylines in CSR form with lane topology, and per-frame traffic
signal states. Adapters (SUMO, WOMD) build it; everything downstream reads it.
Source-specific side data (e.g. the simulator's ground truth) lives in
``extras`` and is never a model input.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from arma.data.codes import AgentType, MapType, SignalState, is_lane
from arma.utils.atomic import write_npz_atomic

# Channels of ``Scene.agent_state`` [N, T, 9].
X, Y, Z, HEADING, VX, VY, LENGTH, WIDTH, HEIGHT = range(9)
STATE_CHANNELS = ("x", "y", "z", "heading", "vx", "vy", "length", "width", "height")
NUM_STATE_CHANNELS = len(STATE_CHANNELS)

# WOMD layout: 91 frames at 10 Hz, 1.1 s of history ending at index 10.
NUM_STEPS = 91
CURRENT_INDEX = 10
DT = 0.1

_HEADING_TOL = 1e-5
_AGENT_CODES = frozenset(int(t) for t in AgentType)
_MAP_CODES = frozenset(int(t) for t in MapType)
_SIGNAL_CODES = frozenset(int(s) for s in SignalState)


class SceneError(ValueError):
    """A scene violates the schema; the message names the scene and the field."""

    def __init__(self, scenario_id: str, field_name: str, reason: str, source: str | None = None):
        self.scenario_id = scenario_id
        self.field = field_name
        self.reason = reason
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}scene {scenario_id!r}, field {field_name!r}: {reason}")


@dataclass
class IdLists:
    """Per-feature lists of map ids in CSR form: ``ids[offsets[k]:offsets[k+1]]`` belong to feature k."""

    offsets: np.ndarray  # int64 [K+1]
    ids: np.ndarray  # int64 [E]

    @classmethod
    def empty(cls, num_features: int) -> IdLists:
        return cls(np.zeros(num_features + 1, np.int64), np.zeros(0, np.int64))

    @classmethod
    def from_lists(cls, lists: list[list[int]]) -> IdLists:
        offsets = np.zeros(len(lists) + 1, np.int64)
        offsets[1:] = np.cumsum([len(x) for x in lists])
        ids = np.fromiter((i for x in lists for i in x), np.int64, count=int(offsets[-1]))
        return cls(offsets, ids)

    def __getitem__(self, k: int) -> np.ndarray:
        return self.ids[self.offsets[k]:self.offsets[k + 1]]

    def to_lists(self) -> list[list[int]]:
        return [self[k].tolist() for k in range(len(self.offsets) - 1)]

    def select(self, keep: np.ndarray, valid_ids: np.ndarray | None = None) -> IdLists:
        """Lists of the features in ``keep`` (indices), restricted to ``valid_ids`` when given."""
        lists = [self[int(k)] for k in keep]
        if valid_ids is not None:
            lists = [x[np.isin(x, valid_ids)] for x in lists]
        return IdLists.from_lists([x.tolist() for x in lists])


TOPOLOGY_FIELDS = ("map_entry", "map_exit", "map_left", "map_right", "map_stop_lanes")


@dataclass
class Scene:
    """One scenario in the canonical schema (see module docstring and README)."""

    scenario_id: str
    timestamps: np.ndarray  # float64 [T]
    current_index: int
    agent_id: np.ndarray  # int64 [N]
    agent_type: np.ndarray  # int8 [N], AgentType
    agent_state: np.ndarray  # float32 [N, T, 9], channels STATE_CHANNELS
    agent_valid: np.ndarray  # bool [N, T]
    ego_index: int
    predict_index: np.ndarray  # int64 [M], tracks to predict
    interest_index: np.ndarray  # int64 [I], objects of interest
    map_points: np.ndarray  # float32 [P, 3]
    map_offsets: np.ndarray  # int64 [K+1]
    map_id: np.ndarray  # int64 [K]
    map_type: np.ndarray  # int16 [K], MapType
    map_speed_limit: np.ndarray  # float32 [K], m/s, 0 where unknown or not a lane
    map_entry: IdLists  # lanes feeding into each lane
    map_exit: IdLists  # lanes each lane feeds into
    map_left: IdLists  # same-direction left neighbours
    map_right: IdLists  # same-direction right neighbours
    map_stop_lanes: IdLists  # lanes controlled by each stop sign
    signal_lane_id: np.ndarray  # int64 [S]
    signal_state: np.ndarray  # int8 [T, S], SignalState
    signal_stop_point: np.ndarray  # float32 [S, 3]
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_agents(self) -> int:
        return int(self.agent_id.shape[0])

    @property
    def num_steps(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def num_map_features(self) -> int:
        return int(self.map_id.shape[0])

    def polyline(self, k: int) -> np.ndarray:
        """Points of map feature k, float32 [n, 3]."""
        return self.map_points[self.map_offsets[k]:self.map_offsets[k + 1]]

    def validate(self, source: str | None = None) -> Scene:
        """Check every invariant; raise :class:`SceneError` at the first violation."""
        _Validator(self, source).run()
        return self

    def save(self, path: str | os.PathLike) -> None:
        """Write the scene atomically as an uncompressed, byte-deterministic ``.npz``."""
        write_npz_atomic(Path(path), self.to_arrays())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Scene:
        """Read a scene written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            return cls.from_arrays({k: z[k] for k in z.files})

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Flat name → array mapping (the on-disk form)."""
        out: dict[str, np.ndarray] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, IdLists):
                out[f"{f.name}.offsets"] = value.offsets
                out[f"{f.name}.ids"] = value.ids
            elif f.name == "extras":
                out.update({f"extras.{k}": np.asarray(v) for k, v in value.items()})
            elif f.name == "scenario_id":
                out[f.name] = np.asarray(value, dtype=np.str_)
            elif f.name in ("current_index", "ego_index"):
                out[f.name] = np.asarray(value, dtype=np.int64)
            else:
                out[f.name] = np.asarray(value)
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> Scene:
        kwargs: dict[str, object] = {}
        for f in dataclasses.fields(cls):
            if f.name in TOPOLOGY_FIELDS:
                kwargs[f.name] = IdLists(arrays[f"{f.name}.offsets"], arrays[f"{f.name}.ids"])
            elif f.name == "extras":
                kwargs[f.name] = {k[len("extras."):]: v for k, v in arrays.items() if k.startswith("extras.")}
            elif f.name == "scenario_id":
                kwargs[f.name] = str(arrays[f.name])
            elif f.name in ("current_index", "ego_index"):
                kwargs[f.name] = int(arrays[f.name])
            else:
                kwargs[f.name] = arrays[f.name]
        return cls(**kwargs)  # type: ignore[arg-type]

    def equals(self, other: Scene) -> bool:
        """Exact equality of every field (NaN equal to NaN)."""
        a, b = self.to_arrays(), other.to_arrays()
        if a.keys() != b.keys():
            return False
        return all(a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
                   for k in a)


_DTYPES: dict[str, np.dtype] = {
    "timestamps": np.dtype(np.float64),
    "agent_id": np.dtype(np.int64),
    "agent_type": np.dtype(np.int8),
    "agent_state": np.dtype(np.float32),
    "agent_valid": np.dtype(np.bool_),
    "predict_index": np.dtype(np.int64),
    "interest_index": np.dtype(np.int64),
    "map_points": np.dtype(np.float32),
    "map_offsets": np.dtype(np.int64),
    "map_id": np.dtype(np.int64),
    "map_type": np.dtype(np.int16),
    "map_speed_limit": np.dtype(np.float32),
    "signal_lane_id": np.dtype(np.int64),
    "signal_state": np.dtype(np.int8),
    "signal_stop_point": np.dtype(np.float32),
}


class _Validator:
    """Checks of :meth:`Scene.validate`, one method per group of fields."""

    def __init__(self, scene: Scene, source: str | None):
        self.s = scene
        self.source = source

    def fail(self, field_name: str, reason: str) -> None:
        raise SceneError(str(self.s.scenario_id), field_name, reason, self.source)

    def run(self) -> None:
        self.check_dtypes()
        self.check_time()
        self.check_agents()
        self.check_map()
        self.check_topology()
        self.check_signals()
        self.check_extras()

    def check_dtypes(self) -> None:
        s = self.s
        if not isinstance(s.scenario_id, str) or not s.scenario_id:
            self.fail("scenario_id", "must be a non-empty string")
        for name, dtype in _DTYPES.items():
            arr = getattr(s, name)
            if not isinstance(arr, np.ndarray):
                self.fail(name, f"must be a numpy array, got {type(arr).__name__}")
            if arr.dtype != dtype:
                self.fail(name, f"dtype {arr.dtype}, expected {dtype}")
        for name in TOPOLOGY_FIELDS:
            lists = getattr(s, name)
            if lists.offsets.dtype != np.int64 or lists.ids.dtype != np.int64:
                self.fail(name, "offsets and ids must be int64")

    def check_time(self) -> None:
        s = self.s
        if s.timestamps.ndim != 1 or s.timestamps.shape[0] < 1:
            self.fail("timestamps", f"shape {s.timestamps.shape}, expected [T] with T >= 1")
        if not np.all(np.isfinite(s.timestamps)) or np.any(np.diff(s.timestamps) <= 0):
            self.fail("timestamps", "must be finite and strictly increasing")
        if not 0 <= s.current_index < s.num_steps:
            self.fail("current_index", f"{s.current_index} outside [0, {s.num_steps})")

    def check_agents(self) -> None:
        s = self.s
        n, t = s.num_agents, s.num_steps
        if s.agent_id.ndim != 1 or n == 0:
            self.fail("agent_id", "scene has no agents")
        if np.unique(s.agent_id).shape[0] != n:
            self.fail("agent_id", "ids are not unique")
        expected = {"agent_type": (n,), "agent_state": (n, t, NUM_STATE_CHANNELS), "agent_valid": (n, t)}
        for name, shape in expected.items():
            if getattr(s, name).shape != shape:
                self.fail(name, f"shape {getattr(s, name).shape}, expected {list(shape)}")
        unknown = sorted(set(np.unique(s.agent_type).tolist()) - _AGENT_CODES)
        if unknown:
            self.fail("agent_type", f"unknown codes {unknown}")
        valid_states = s.agent_state[s.agent_valid]  # [V, 9]
        if not np.all(np.isfinite(valid_states)):
            bad = np.argwhere(~np.isfinite(s.agent_state) & s.agent_valid[..., None])[0]
            self.fail("agent_state", f"NaN/inf in a valid state (agent {bad[0]}, frame {bad[1]}, "
                                     f"channel {STATE_CHANNELS[bad[2]]})")
        heading = valid_states[:, HEADING]
        if heading.size and np.max(np.abs(heading)) > np.pi + _HEADING_TOL:
            self.fail("agent_state", "heading outside [-pi, pi] in a valid state")
        if not 0 <= s.ego_index < n:
            self.fail("ego_index", f"{s.ego_index} outside [0, {n})")
        if not s.agent_valid[s.ego_index, s.current_index]:
            self.fail("ego_index", f"ego (agent {s.ego_index}) is not valid at the current frame")
        for name in ("predict_index", "interest_index"):
            idx = getattr(s, name)
            if idx.ndim != 1 or np.any((idx < 0) | (idx >= n)) or np.unique(idx).shape[0] != idx.shape[0]:
                self.fail(name, f"must be unique agent indices in [0, {n})")
        invalid_predict = s.predict_index[~s.agent_valid[s.predict_index, s.current_index]]
        if invalid_predict.size:
            self.fail("predict_index", f"tracks to predict {invalid_predict.tolist()} are invalid "
                                       "at the current frame")

    def check_map(self) -> None:
        s = self.s
        k = s.num_map_features
        if s.map_points.ndim != 2 or s.map_points.shape[1] != 3:
            self.fail("map_points", f"shape {s.map_points.shape}, expected [P, 3]")
        if not np.all(np.isfinite(s.map_points)):
            self.fail("map_points", "NaN/inf in map points")
        off = s.map_offsets
        if off.shape != (k + 1,) or off[0] != 0 or off[-1] != s.map_points.shape[0]:
            self.fail("map_offsets", f"must have K+1={k + 1} entries from 0 to P={s.map_points.shape[0]}")
        if np.any(np.diff(off) < 1):
            self.fail("map_offsets", "every map feature needs at least one point")
        for name in ("map_type", "map_speed_limit"):
            if getattr(s, name).shape != (k,):
                self.fail(name, f"shape {getattr(s, name).shape}, expected [{k}]")
        if np.unique(s.map_id).shape[0] != k:
            self.fail("map_id", "ids are not unique")
        unknown = sorted(set(np.unique(s.map_type).tolist()) - _MAP_CODES)
        if unknown:
            self.fail("map_type", f"unknown codes {unknown}")
        if not np.all(np.isfinite(s.map_speed_limit)) or np.any(s.map_speed_limit < 0):
            self.fail("map_speed_limit", "must be finite and >= 0")

    def check_topology(self) -> None:
        s = self.s
        k = s.num_map_features
        lane_ids = s.map_id[is_lane(s.map_type)]
        for name in TOPOLOGY_FIELDS:
            lists: IdLists = getattr(s, name)
            if lists.offsets.shape != (k + 1,) or lists.offsets[0] != 0 or np.any(np.diff(lists.offsets) < 0) \
                    or lists.offsets[-1] != lists.ids.shape[0]:
                self.fail(name, f"malformed CSR lists (need K+1={k + 1} non-decreasing offsets ending at "
                                f"{lists.ids.shape[0]})")
            dangling = np.setdiff1d(lists.ids, lane_ids)
            if dangling.size:
                self.fail(name, f"dangling lane ids {dangling[:5].tolist()}")

    def check_signals(self) -> None:
        s = self.s
        n_sig = s.signal_lane_id.shape[0]
        if s.signal_state.shape != (s.num_steps, n_sig):
            self.fail("signal_state", f"shape {s.signal_state.shape}, expected [{s.num_steps}, {n_sig}]")
        if s.signal_stop_point.shape != (n_sig, 3) or not np.all(np.isfinite(s.signal_stop_point)):
            self.fail("signal_stop_point", f"must be finite with shape [{n_sig}, 3]")
        unknown = sorted(set(np.unique(s.signal_state).tolist()) - _SIGNAL_CODES)
        if unknown:
            self.fail("signal_state", f"unknown codes {unknown}")
        dangling = np.setdiff1d(s.signal_lane_id, s.map_id[is_lane(s.map_type)])
        if dangling.size:
            self.fail("signal_lane_id", f"dangling lane ids {dangling[:5].tolist()}")

    def check_extras(self) -> None:
        for key, value in self.s.extras.items():
            if not isinstance(key, str) or not key or not isinstance(value, np.ndarray) or value.dtype == object:
                self.fail(f"extras.{key}", "extras must map names to non-object numpy arrays")
