"""Checked inputs of the realism metrics: the log and the rollouts of the simulated objects as one batch.

Sample 0 is the logged future, samples 1..R the rollouts; every sample carries the logged
history (steps 0..current). Objects are the *simulated* ones (valid at the current step) in
scene order; the *evaluated* ones (tracks to predict plus the SDC) are a subset of them.
Box sizes are the logged ones over the history and the current step's afterwards, for the
log and the rollouts alike (as the official code does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from arma.data.codes import AgentType, is_road_edge
from arma.data.scene import HEADING, HEIGHT, LENGTH, WIDTH, Scene, SceneError, X, Y, Z

SIM_STEPS = 80  # simulated steps after the current one
DT = 0.1  # seconds per step
DTYPE = torch.float64


@dataclass
class Batch:
    """Log + rollouts of the simulated objects over all T steps; sample 0 is the log."""

    x: Tensor  # float64 [S, A, T], S = R + 1
    y: Tensor  # float64 [S, A, T]
    z: Tensor  # float64 [S, A, T]
    heading: Tensor  # float64 [S, A, T]
    valid: Tensor  # bool [S, A, T]: logged validity for the log, history validity then True for rollouts
    length: Tensor  # float64 [A, T]
    width: Tensor  # float64 [A, T]
    height: Tensor  # float64 [A, T]
    object_id: np.ndarray  # int64 [A]
    object_type: Tensor  # int64 [A]
    eval_index: Tensor  # int64 [E], positions in A of the evaluated objects, by ascending object id
    current_index: int

    @property
    def num_rollouts(self) -> int:
        return int(self.x.shape[0]) - 1

    @property
    def log_valid(self) -> Tensor:
        """Logged validity of every simulated object, bool [A, T]."""
        return self.valid[0]

    @property
    def is_vehicle(self) -> Tensor:
        """bool [E]."""
        return self.object_type[self.eval_index] == int(AgentType.VEHICLE)

    def future(self, t: Tensor) -> Tensor:
        """The steps after the current one of a [..., T] tensor -> [..., 80]."""
        return t[..., self.current_index + 1:]


def simulated_object_ids(scene: Scene) -> np.ndarray:
    """Ids of the objects a submission must simulate: those valid at the current step, int64 [A]."""
    return scene.agent_id[scene.agent_valid[:, scene.current_index]]


def evaluated_object_ids(scene: Scene) -> np.ndarray:
    """Ids of the objects the metrics score: the tracks to predict plus the SDC, ascending, int64 [E]."""
    return np.unique(np.concatenate([scene.agent_id[scene.predict_index], scene.agent_id[[scene.ego_index]]]))


def _fail(scene: Scene, field_name: str, reason: str) -> None:
    raise SceneError(str(scene.scenario_id), field_name, reason)


def check_scene(scene: Scene) -> None:
    """Raise SceneError unless the official metric can score ``scene``."""
    if scene.num_steps != scene.current_index + 1 + SIM_STEPS:
        _fail(scene, "timestamps", f"{scene.num_steps} steps, expected current_index + 1 + {SIM_STEPS} = "
                                   f"{scene.current_index + 1 + SIM_STEPS}")
    current = scene.agent_valid[:, scene.current_index]  # [N]
    if not current[scene.ego_index]:
        _fail(scene, "ego_index", f"the SDC (agent {scene.ego_index}) is invalid at the current step")
    invalid = scene.predict_index[~current[scene.predict_index]]
    if invalid.size:
        _fail(scene, "predict_index", f"tracks to predict {invalid.tolist()} are invalid at the current step "
                                      "(the official metric refuses them)")
    lengths = np.diff(scene.map_offsets)  # [K]
    if not np.any(is_road_edge(scene.map_type) & (lengths >= 2)):
        _fail(scene, "map_type", "no road edge with >= 2 points (the official metric refuses such scenes)")


def _check_rollouts(scene: Scene, object_id: np.ndarray, poses: dict[str, np.ndarray]) -> None:
    if object_id.ndim != 1 or object_id.dtype.kind not in "iu":
        _fail(scene, "object_id", f"must be integer ids [A], got dtype {object_id.dtype} shape {object_id.shape}")
    if np.unique(object_id).size != object_id.size:
        _fail(scene, "object_id", "ids are not unique")
    unknown = np.setdiff1d(object_id, scene.agent_id)
    if unknown.size:
        _fail(scene, "object_id", f"ids {unknown[:5].tolist()} are not objects of the scene")
    required = simulated_object_ids(scene)
    extra = np.setdiff1d(object_id, required)
    if extra.size:
        _fail(scene, "object_id", f"ids {extra[:5].tolist()} are not valid at the current step (not sim agents)")
    missing = np.setdiff1d(required, object_id)
    if missing.size:
        _fail(scene, "object_id", f"sim agents {missing[:5].tolist()} are missing from the rollouts")
    num_rollouts = None
    for name, arr in poses.items():
        if arr.ndim != 3 or arr.shape[1:] != (object_id.size, SIM_STEPS) or arr.shape[0] < 1:
            _fail(scene, name, f"shape {list(arr.shape)}, expected [R, {object_id.size}, {SIM_STEPS}] with R >= 1")
        if num_rollouts is not None and arr.shape[0] != num_rollouts:
            _fail(scene, name, f"{arr.shape[0]} rollouts, x has {num_rollouts}")
        num_rollouts = arr.shape[0]
        if not np.all(np.isfinite(arr)):
            _fail(scene, name, "NaN/inf poses")


def _to_numpy(a: np.ndarray | Tensor) -> np.ndarray:
    return a.detach().cpu().numpy() if isinstance(a, Tensor) else np.asarray(a)


def build_batch(scene: Scene, object_id: np.ndarray | Tensor, x: np.ndarray | Tensor, y: np.ndarray | Tensor,
                z: np.ndarray | Tensor, heading: np.ndarray | Tensor) -> Batch:
    """Check the scene and the rollouts (poses [R, A, 80], objects in any order) and stack them with the log."""
    check_scene(scene)
    ids = _to_numpy(object_id)
    poses = {"x": _to_numpy(x), "y": _to_numpy(y), "z": _to_numpy(z), "heading": _to_numpy(heading)}
    _check_rollouts(scene, ids, poses)
    cur = scene.current_index
    agents = np.flatnonzero(scene.agent_valid[:, cur])  # [A] scene indices, scene order
    sim_ids = scene.agent_id[agents]
    column = {int(i): k for k, i in enumerate(ids.tolist())}
    order = np.asarray([column[int(i)] for i in sim_ids.tolist()], np.int64)  # rollout column of each sim agent
    state = torch.from_numpy(scene.agent_state[agents].astype(np.float64))  # [A, T, 9]
    valid = torch.from_numpy(scene.agent_valid[agents])  # [A, T]
    channels = {}
    for name, channel in (("x", X), ("y", Y), ("z", Z), ("heading", HEADING)):
        # Rounded to float32 as a submission stores them.
        sim = torch.from_numpy(poses[name][:, order].astype(np.float32).astype(np.float64))  # [R, A, 80]
        hist = state[None, :, :cur + 1, channel].expand(sim.shape[0] + 1, -1, -1)  # [S, A, cur+1]
        future = torch.cat([state[None, :, cur + 1:, channel], sim], dim=0)  # [S, A, 80]
        channels[name] = torch.cat([hist, future], dim=-1)  # [S, A, T]
    num_samples = channels["x"].shape[0]
    sim_valid = torch.cat([valid[:, :cur + 1], torch.ones_like(valid[:, cur + 1:])], dim=-1)  # [A, T]
    all_valid = torch.cat([valid[None], sim_valid[None].expand(num_samples - 1, -1, -1)], dim=0)  # [S, A, T]
    dims = {}
    for name, channel in (("length", LENGTH), ("width", WIDTH), ("height", HEIGHT)):
        d = state[:, :, channel].clone()  # [A, T]
        d[:, cur + 1:] = d[:, cur:cur + 1]
        dims[name] = d
    position = {int(i): k for k, i in enumerate(sim_ids.tolist())}
    eval_index = torch.tensor([position[int(i)] for i in evaluated_object_ids(scene).tolist()], dtype=torch.int64)
    return Batch(**channels, valid=all_valid, **dims, object_id=sim_ids,
                 object_type=torch.from_numpy(scene.agent_type[agents].astype(np.int64)), eval_index=eval_index,
                 current_index=cur)
