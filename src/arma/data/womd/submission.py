"""Sim Agents Challenge export: rollouts -> sharded ``SimAgentsChallengeSubmission`` binprotos.

Each shard ``<prefix>.binproto-00003-of-00010`` is one serialized submission message:
the ``ScenarioRollouts`` of its scenarios and the method's metadata. Shards are written
by streaming one scenario at a time (a serialized message is the concatenation of its
fields), so memory stays at one scenario. ``package_submission`` makes the ``.tar.gz``
that the challenge server takes.
"""

from __future__ import annotations

import dataclasses
import os
import re
import tarfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from arma.data.scene import Scene
from arma.data.womd.proto import sim_agents_submission_pb2 as pb

SIM_STEPS = 80  # 8 s at 10 Hz after the current frame
NUM_ROLLOUTS = 32  # rollouts per scenario the challenge expects
_ROLLOUTS_KEY = b"\x0a"  # SimAgentsChallengeSubmission.scenario_rollouts: field 1, length-delimited
_PARAMETERS = re.compile(r"\d+(\.\d+)?[KMBT]?")
_INT32 = np.iinfo(np.int32)


@dataclass
class Rollouts:
    """Simulated futures of one scenario: R joint rollouts of A objects over 80 steps."""

    scenario_id: str
    object_id: np.ndarray  # int64 [A]
    x: np.ndarray  # float32 [R, A, 80]
    y: np.ndarray  # float32 [R, A, 80]
    z: np.ndarray  # float32 [R, A, 80]
    heading: np.ndarray  # float32 [R, A, 80]

    def check(self) -> Rollouts:
        """Raise ValueError naming the scenario and the field unless shapes, ids and values are sound."""
        where = f"rollouts of scenario {self.scenario_id!r}"
        if not self.scenario_id:
            raise ValueError(f"{where}: empty scenario_id")
        ids = np.asarray(self.object_id)
        if ids.ndim != 1 or np.unique(ids).size != ids.size:
            raise ValueError(f"{where}, field 'object_id': must be unique ids [A]")
        if ids.size and (ids.min() < _INT32.min or ids.max() > _INT32.max):
            raise ValueError(f"{where}, field 'object_id': ids outside int32")
        for name in ("x", "y", "z", "heading"):
            arr = np.asarray(getattr(self, name))
            if arr.ndim != 3 or arr.shape[1:] != (ids.size, SIM_STEPS):
                raise ValueError(f"{where}, field {name!r}: shape {arr.shape}, "
                                 f"expected [R, {ids.size}, {SIM_STEPS}]")
            if arr.shape[0] != self.num_rollouts:
                raise ValueError(f"{where}, field {name!r}: {arr.shape[0]} rollouts, x has "
                                 f"{self.num_rollouts}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{where}, field {name!r}: NaN/inf")
        return self

    @property
    def num_rollouts(self) -> int:
        return int(np.shape(self.x)[0])

    def to_proto(self) -> pb.ScenarioRollouts:
        self.check()
        proto = pb.ScenarioRollouts(scenario_id=self.scenario_id)
        ids = np.asarray(self.object_id).tolist()
        # [R, A, 80] each
        x, y, z, heading = (np.asarray(c, np.float32) for c in (self.x, self.y, self.z, self.heading))
        for r in range(self.num_rollouts):
            joint = proto.joint_scenes.add()
            for a, object_id in enumerate(ids):
                joint.simulated_trajectories.add(object_id=object_id, center_x=x[r, a].tolist(),
                                                 center_y=y[r, a].tolist(), center_z=z[r, a].tolist(),
                                                 heading=heading[r, a].tolist())
        return proto

    @classmethod
    def from_proto(cls, proto: pb.ScenarioRollouts) -> Rollouts:
        """Arrays of a ScenarioRollouts; every joint scene must list the same objects in the same order."""
        joints = list(proto.joint_scenes)
        ids = [t.object_id for t in joints[0].simulated_trajectories] if joints else []
        for r, joint in enumerate(joints):
            if [t.object_id for t in joint.simulated_trajectories] != ids:
                raise ValueError(f"rollouts of scenario {proto.scenario_id!r}, joint_scenes[{r}]: objects "
                                 "differ from joint_scenes[0]")
        channels = [np.array([[list(getattr(t, name)) for t in j.simulated_trajectories] for j in joints],
                             np.float32).reshape(len(joints), len(ids), -1)
                    for name in ("center_x", "center_y", "center_z", "heading")]  # [R, A, S] each
        return cls(proto.scenario_id, np.asarray(ids, np.int64), *channels).check()


@dataclass(frozen=True)
class SubmissionMetadata:
    """The method description every shard carries (fields of SimAgentsChallengeSubmission)."""

    account_name: str  # e-mail registered at waymo.com/open
    unique_method_name: str
    authors: tuple[str, ...]
    affiliation: str
    description: str
    method_link: str
    num_model_parameters: str  # e.g. "24", "200K", "7M"
    acknowledge_complies_with_closed_loop_requirement: bool
    uses_lidar_data: bool = False
    uses_camera_data: bool = False
    uses_public_model_pretraining: bool = False
    public_model_names: tuple[str, ...] = field(default_factory=tuple)

    def check(self) -> SubmissionMetadata:
        for name in ("account_name", "unique_method_name", "affiliation", "description", "method_link"):
            if not getattr(self, name):
                raise ValueError(f"submission metadata: {name} is required")
        if not self.authors:
            raise ValueError("submission metadata: authors is required")
        if not _PARAMETERS.fullmatch(self.num_model_parameters):
            raise ValueError(f"submission metadata: num_model_parameters={self.num_model_parameters!r} must "
                             "be a number with an optional K/M/B/T suffix")
        if not self.acknowledge_complies_with_closed_loop_requirement:
            raise ValueError("submission metadata: acknowledge_complies_with_closed_loop_requirement must be "
                             "true (the method must simulate closed-loop at 10 Hz)")
        return self

    def to_proto(self) -> pb.SimAgentsChallengeSubmission:
        self.check()
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields.update(authors=list(self.authors), public_model_names=list(self.public_model_names))
        return pb.SimAgentsChallengeSubmission(
            submission_type=pb.SimAgentsChallengeSubmission.SIM_AGENTS_SUBMISSION, **fields)


def submission_object_ids(scene: Scene) -> np.ndarray:
    """Ids of the objects to simulate: those valid at the current frame, int64 [A]."""
    return scene.agent_id[scene.agent_valid[:, scene.current_index]]


def shard_path(prefix: str | os.PathLike, index: int, num_shards: int) -> Path:
    """``<prefix>.binproto-00003-of-00010``."""
    if not 0 <= index < num_shards:
        raise ValueError(f"shard index {index} outside [0, {num_shards})")
    return Path(f"{prefix}.binproto-{index:05d}-of-{num_shards:05d}")


def write_submission_shard(prefix: str | os.PathLike, index: int, num_shards: int,
                           rollouts: Iterable[Rollouts], metadata: SubmissionMetadata) -> Path:
    """Write one shard (atomically), streaming its scenarios; returns its path."""
    path = shard_path(prefix, index, num_shards)
    header = metadata.to_proto().SerializeToString()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(header)
            for item in rollouts:
                data = item.to_proto().SerializeToString()
                f.write(_ROLLOUTS_KEY + _varint(len(data)) + data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_submission(prefix: str | os.PathLike, rollouts: Sequence[Rollouts], metadata: SubmissionMetadata,
                     num_shards: int = 1) -> list[Path]:
    """Split the scenarios into ``num_shards`` contiguous shards and write them; returns the paths."""
    bounds = np.linspace(0, len(rollouts), num_shards + 1).round().astype(int)  # [num_shards+1]
    return [write_submission_shard(prefix, i, num_shards, rollouts[bounds[i]:bounds[i + 1]], metadata)
            for i in range(num_shards)]


def read_submission(path: str | os.PathLike) -> pb.SimAgentsChallengeSubmission:
    """Parse one shard."""
    return pb.SimAgentsChallengeSubmission.FromString(Path(path).read_bytes())


def read_rollouts(paths: Iterable[str | os.PathLike]) -> Iterator[Rollouts]:
    """The Rollouts of every scenario of the given shards, in order."""
    for path in paths:
        for proto in read_submission(path).scenario_rollouts:
            yield Rollouts.from_proto(proto)


def package_submission(paths: Sequence[str | os.PathLike], tar_path: str | os.PathLike) -> Path:
    """Bundle the shards into the ``.tar.gz`` uploaded to the challenge (shards at the archive's root)."""
    tar_path = Path(tar_path)
    tar_path.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(tar_path, "w:gz") as tar:
        for path in paths:
            tar.add(path, arcname=Path(path).name)
    return tar_path


def _varint(value: int) -> bytes:
    out = bytearray()
    while value >= 0x80:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def check_submission(paths: Sequence[str | os.PathLike], scenes: Mapping[str, Scene],
                     num_rollouts: int = NUM_ROLLOUTS) -> int:
    """Validate submission shards against the scenarios they simulate: each shard's metadata, every scenario of
    ``scenes`` at most once, exactly its objects valid at the current frame, ``num_rollouts`` rollouts of 80 steps.
    Raises ValueError naming the shard and the scenario; returns the number of scenarios."""
    seen: set[str] = set()
    for path in paths:
        shard = read_submission(path)
        try:
            SubmissionMetadata(**{f.name: getattr(shard, f.name) for f in dataclasses.fields(SubmissionMetadata)}
                               ).check()
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
        for proto in shard.scenario_rollouts:
            try:
                rollouts = Rollouts.from_proto(proto)
            except ValueError as err:
                raise ValueError(f"{path}: {err}") from None
            sid = rollouts.scenario_id
            if sid not in scenes or sid in seen:
                raise ValueError(f"{path}: scenario {sid!r} " + ("twice" if sid in seen else "is not in the split"))
            seen.add(sid)
            expected = np.sort(submission_object_ids(scenes[sid]))
            if not np.array_equal(np.sort(rollouts.object_id), expected):
                raise ValueError(f"{path}: scenario {sid!r}: objects {sorted(rollouts.object_id.tolist())} are not "
                                 f"those valid at the current frame {expected.tolist()}")
            if rollouts.num_rollouts != num_rollouts:
                raise ValueError(f"{path}: scenario {sid!r}: {rollouts.num_rollouts} rollouts, expected "
                                 f"{num_rollouts}")
    return len(seen)
