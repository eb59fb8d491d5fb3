"""Rollouts of evaluation batches: one policy per checkpoint, per-batch plans (an injected target per scene or
sampled meta-actions), and seeds that depend only on the run seed and the scenes (so every model kind and every
process split sees the same draws for the same scenes). Three checkpoints need no network: ``ckpt=log`` replays
the logged futures (the benchmarks' ceiling: every sample is the log), ``ckpt=momentum`` and
``ckpt=constant_velocity`` extrapolate the ego from the current frame (constant speed at the yaw rate of the last
two frames, or straight on) with every other agent from the log: the control rows, which no injection can move."""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from arma.evaluation.generate import FOUNDATION, check_frames
from arma.kinematics.extrapolate import constant_turn_rate, momentum_yaw_rate
from arma.models.checkpoint import TrainedNetworks
from arma.rollout import RolloutConfig, RolloutResult, SamplingConfig, StepFn
from arma.rollout.buffers import simulated_agents
from arma.rollout.plan import MetaPlan, build_plan
from arma.rollout.policy import Policy
from arma.training.collate import TrainBatch
from arma.utils.errors import UserError

LOG_REPLAY = "log"
MOMENTUM = "momentum"
CONSTANT_VELOCITY = "constant_velocity"
REPLAYS = (LOG_REPLAY, MOMENTUM, CONSTANT_VELOCITY)  # ckpt= values that need no checkpoint


@dataclass(frozen=True)
class Sampling:
    """What one evaluation samples: R rollouts of S steps with these meta-action sources and injection length."""

    num_rollouts: int
    num_steps: int
    ego: str
    others: str
    inject_frames: int
    sampling: SamplingConfig
    seed: int


def make_policy(nets: TrainedNetworks, step_fn: StepFn, num_rollouts: int, num_steps: int, current: int,
                sampling: SamplingConfig) -> Policy:
    check_frames(nets, num_steps, current, "eval.num_steps")
    return Policy(nets, step_fn, RolloutConfig(num_rollouts=num_rollouts, num_steps=num_steps, current_index=current,
                                               sampling=sampling))


def batch_generator(seed: int, scenario_ids: Sequence[str], device: torch.device) -> torch.Generator:
    """A generator seeded by the run seed and the batch's scenario ids."""
    digest = hashlib.sha1(("|".join([str(seed), *scenario_ids])).encode()).digest()
    return torch.Generator(device=device).manual_seed(int.from_bytes(digest[:8], "little") & (2**63 - 1))


def forced_frames(nets: TrainedNetworks | None, inject_frames: int, num_steps: int) -> int:
    """Frames from the current one over which a scene's target is forced on its ego: ``inject_frames``, the whole
    future for an interval model (long-interval, regression), none for a foundation or the replayed log."""
    if nets is None or nets.stage == FOUNDATION:
        return 0
    return num_steps if nets.meta_horizon == "interval" else inject_frames


def batch_plan(batch: TrainBatch, nets: TrainedNetworks, policy: Policy, ego: str, others: str,
               targets: Sequence[int] | None, inject_frames: int, num_steps: int) -> MetaPlan:
    """The plan of a batch: sources (a foundation takes none), and each scene's target forced on its ego from the
    current frame over :func:`forced_frames`."""
    if nets.stage == FOUNDATION:
        ego = others = FOUNDATION
    simulated = simulated_agents(batch.inputs, batch.current_index)
    agent_id = torch.zeros_like(batch.ego_index)[:, None].expand(-1, simulated.shape[1])
    plan = build_plan(batch.meta_action, batch.long_label, simulated, batch.ego_index, agent_id,
                      batch.current_index, num_steps, policy.horizon, ego=ego, others=others)
    frames = forced_frames(nets, inject_frames, num_steps)
    if targets is not None and frames:
        now = batch.current_index
        assert plan.forced is not None
        for b, target in enumerate(targets):
            plan.forced[b, int(batch.ego_index[b]), now:now + frames] = int(target)
    return plan


def run_batch(policy: Policy, batch: TrainBatch, plan: MetaPlan, seed: int, device: torch.device) -> RolloutResult:
    return policy.run(batch.inputs.to(device), plan.to(device), batch_generator(seed, batch.scenario_id, device))


def log_replay(batch: TrainBatch, num_rollouts: int, num_steps: int) -> RolloutResult:
    """The logged futures as R identical rollouts (x, y, θ, speed; an invalid frame holds the last valid pose)."""
    frames = batch.current_index + 1 + num_steps
    log = batch.log_state[:, :, :frames].double()  # [B, N, T, 5]
    valid = batch.log_valid[:, :, :frames]
    state = torch.cat((log[..., :3], log[..., 3:5].norm(dim=-1, keepdim=True)), dim=-1)  # [B, N, T, 4]
    last = torch.cummax(torch.where(valid, torch.arange(frames), 0), dim=2).values  # [B, N, T]
    state = state.gather(2, last[..., None].expand_as(state))
    repeat = lambda t: t[:, None].expand(-1, num_rollouts, *t.shape[1:])  # noqa: E731
    future = batch.meta_action[:, :, batch.current_index:batch.current_index + num_steps]  # [B, N, S]
    return RolloutResult(states=repeat(state), valid=repeat(valid), tokens=repeat(torch.full_like(future, -1)),
                         meta_actions=repeat(future), logits=None)


def extrapolated(batch: TrainBatch, num_rollouts: int, num_steps: int, dt: float, turning: bool) -> RolloutResult:
    """The log replay with each scene's ego extrapolated from the current frame: constant speed, at the yaw rate
    of the last two frames (``turning``) or straight on. An ego without a valid previous frame goes straight."""
    replay = log_replay(batch, num_rollouts, num_steps)
    now, rows = batch.current_index, torch.arange(batch.ego_index.shape[0])
    prev = max(now - 1, 0)  # no previous frame at the first one: straight on
    ego = replay.states[rows, 0, batch.ego_index]  # [B, T, 4]
    yaw = momentum_yaw_rate(ego[:, prev], ego[:, now], dt)  # [B]
    if not turning or prev == now:
        yaw = torch.zeros_like(yaw)
    yaw = torch.where(batch.log_valid[rows, batch.ego_index, prev], yaw, 0.0)
    future = constant_turn_rate(ego[:, now], yaw, num_steps, dt)  # [B, S, 4]
    states = replay.states.clone()
    states[rows, :, batch.ego_index, now + 1:] = future[:, None].to(states)
    valid = replay.valid.clone()
    valid[rows, :, batch.ego_index, now + 1:] = True
    meta = replay.meta_actions.clone()
    meta[rows, :, batch.ego_index] = -1  # the extrapolation follows no meta-action
    return dataclasses.replace(replay, states=states, valid=valid, meta_actions=meta)


def replay_futures(kind: str, batch: TrainBatch, num_rollouts: int, num_steps: int, dt: float) -> RolloutResult:
    """The futures of a ``ckpt=`` that needs no network (:data:`REPLAYS`)."""
    if kind == LOG_REPLAY:
        return log_replay(batch, num_rollouts, num_steps)
    if kind not in REPLAYS:
        raise UserError(f"ckpt={kind!r}: not one of {list(REPLAYS)}")
    return extrapolated(batch, num_rollouts, num_steps, dt, turning=kind == MOMENTUM)


def sample_futures(nets: TrainedNetworks | None, step_fn: StepFn | None, batch: TrainBatch, how: Sampling,
                   targets: Sequence[int] | None, device: torch.device, replay: str = LOG_REPLAY,
                   dt: float = 0.1) -> RolloutResult:
    """Rollouts of a batch under ``how`` (targets: each scene's class injected into its ego, or None); the
    ``replay`` futures (:func:`replay_futures`, ``dt`` s per frame) when ``nets`` is None."""
    if nets is None:
        return replay_futures(replay, batch, how.num_rollouts, how.num_steps, dt)
    assert step_fn is not None
    policy = make_policy(nets, step_fn, how.num_rollouts, how.num_steps, batch.current_index, how.sampling)
    plan = batch_plan(batch, nets, policy, how.ego, how.others, targets, how.inject_frames, how.num_steps)
    return run_batch(policy, batch, plan, how.seed, device)


def states_of(result: RolloutResult, b: int) -> np.ndarray:
    """Scene ``b``'s rollout states as float64 numpy [R, n, T, 4] (x, y, θ, v)."""
    return result.states[b].double().cpu().numpy()
