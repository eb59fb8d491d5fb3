"""Rolling-horizon inference of discrete CTRA action tokens from logged tracks (paper App. B.4).

For every frame t, all agents at once: fit k continuous controls so that the
CTRA rollout from the current reconstructed state matches the targets of
frames t+1..t+k (:mod:`arma.kinematics.horizon`, warm-started from the previous
frame's solution), keep the first control, snap it to its nearest bin, and
integrate the snapped control to get the state at t+1. The fit starts from the
reconstructed, not the logged, state, so quantisation errors are corrected by
later tokens instead of accumulating. At the first frame of every valid segment
(an agent's first appearance, or after a gap) the state is re-initialised from
the targets (:mod:`arma.kinematics.targets`).

The token at frame t is the action taking t to t+1; it is -1 where frames t and
t+1 are not both valid.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch

from arma.data.scene import Scene
from arma.kinematics.config import TokensConfig, tokens_config
from arma.kinematics.ctra import THETA, V, step
from arma.kinematics.horizon import fit_controls, prior_matrix, residual_weights
from arma.kinematics.targets import Segments, segments, target_states
from arma.kinematics.tracks import AgentTracks, as_tracks
from arma.kinematics.vocab import ActionVocab

NO_TOKEN = -1
_DTYPE = torch.float64
_DT_RTOL = 1e-3


class ActionLabels(NamedTuple):
    """Result of :func:`infer_actions`, leading dims ``[...]`` as the input's."""

    tokens: np.ndarray  # int64 [..., T], NO_TOKEN where (t, t+1) is not a valid pair
    states: np.ndarray  # float32 [..., T, 4], reconstructed (x, y, θ, v); 0 where invalid
    valid: np.ndarray  # bool [..., T], frames with a reconstructed state (the logged validity)


def finite_difference_controls(target: np.ndarray, seg: Segments, dt: float) -> np.ndarray:
    """Controls [R, T, 2] that move target t to t+1 in speed and heading; 0 without a valid pair."""
    pair = seg.end[:, :-1] > np.arange(target.shape[1] - 1)  # [R, T-1], t+1 in t's segment
    acc = np.diff(target[..., V], axis=1) / dt
    yaw = (np.remainder(np.diff(target[..., THETA], axis=1) + np.pi, 2 * np.pi) - np.pi) / dt
    out = np.where(pair[..., None], np.stack([acc, yaw], -1), 0.0)  # [R, T-1, 2]
    return np.pad(out, ((0, 0), (0, 1), (0, 0)))


def _check_dt(source: Scene | Sequence[Scene] | AgentTracks, dt: float) -> None:
    """Raise if the scenes' frame period differs from the configured ``dt``."""
    scenes = [source] if isinstance(source, Scene) else [] if isinstance(source, AgentTracks) else source
    for s in scenes:
        steps = np.diff(s.timestamps)
        if steps.size and not np.allclose(steps, dt, rtol=_DT_RTOL):
            raise ValueError(f"scene {s.scenario_id!r}: frame period {np.median(steps)} s, config dt {dt} s")


def rolling_fit(tracks: AgentTracks, vocab: ActionVocab, cfg: TokensConfig) -> tuple[np.ndarray, np.ndarray]:
    """Tokens int64 [R, T] and reconstructed states float64 [R, T, 4] of flat tracks [R, T]."""
    ic, dt, k = cfg.inference, cfg.dt, cfg.inference.horizon
    r, t_steps = tracks.valid.shape
    seg = segments(tracks.valid)
    target_np = target_states(tracks, seg, ic, dt)  # [R, T, 4]
    pad = ((0, 0), (0, k), (0, 0))
    target = torch.from_numpy(np.pad(target_np, pad))  # [R, T+k, 4]
    guess = torch.from_numpy(np.pad(finite_difference_controls(target_np, seg, dt), pad))  # [R, T+k, 2]
    starts = torch.from_numpy(seg.start == np.arange(t_steps))  # [R, T]
    active = torch.from_numpy(tracks.valid & (seg.end > np.arange(t_steps)))  # [R, T], (t, t+1) valid
    in_window = torch.from_numpy(seg.end[:, :, None] >= np.arange(t_steps)[:, None] + np.arange(1, k + 1))  # [R, T, k]
    weights = residual_weights(ic, _DTYPE)  # [4]
    prior = prior_matrix(ic, k, _DTYPE)  # [2k, 2k]
    lower = torch.stack([vocab.acc_bins[0], vocab.yaw_bins[0]]).to(_DTYPE)  # [2]
    upper = torch.stack([vocab.acc_bins[-1], vocab.yaw_bins[-1]]).to(_DTYPE)  # [2]

    tokens = torch.full((r, t_steps), NO_TOKEN, dtype=torch.int64)
    states = torch.zeros(r, t_steps, 4, dtype=_DTYPE)
    state = target[:, 0]  # [R, 4]
    controls = guess[:, :k]  # [R, k, 2]
    for t in range(t_steps):
        start = starts[:, t]  # [R]
        state = torch.where(start[:, None], target[:, t], state)
        states[:, t] = state
        if t == t_steps - 1:
            break
        shifted = torch.cat([controls[:, 1:], guess[:, t + k - 1:t + k]], 1)
        controls = torch.where(start[:, None, None], guess[:, t:t + k], shifted)
        weight = (in_window[:, t] & active[:, t, None]).to(_DTYPE)[..., None] * weights  # [R, k, 4]
        controls = fit_controls(state, controls, target[:, t + 1:t + 1 + k], weight, prior, ic.damping,
                                ic.iterations, dt, lower, upper)
        token = vocab.encode_controls(controls[:, 0])  # [R]
        tokens[:, t] = torch.where(active[:, t], token, NO_TOKEN)
        nxt = step(state, vocab.decode_controls(token).to(_DTYPE), dt)
        state = torch.where(active[:, t, None], nxt, state)
    states = torch.where(torch.from_numpy(tracks.valid)[..., None], states, 0.0)
    return tokens.numpy(), states.numpy()


def infer_actions(source: Scene | Sequence[Scene] | AgentTracks, vocab: ActionVocab,
                  cfg: TokensConfig | Any | None = None) -> ActionLabels:
    """Action tokens and reconstructed states of a Scene ([N, T]), a list of Scenes ([B, N_max, T],
    padded with invalid agents) or :class:`AgentTracks` (its own leading dims).

    ``cfg`` is the ``tokens`` config group (TokensConfig, mapping or DictConfig; None: defaults).
    """
    tc = tokens_config(cfg)
    _check_dt(source, tc.dt)
    tracks = as_tracks(source)
    lead, t_steps = tracks.lead_shape, tracks.num_steps
    with torch.no_grad():
        tokens, states = rolling_fit(tracks.flat(), vocab, tc)
    return ActionLabels(tokens=tokens.reshape(*lead, t_steps),
                        states=states.astype(np.float32).reshape(*lead, t_steps, 4),
                        valid=tracks.valid.reshape(*lead, t_steps).astype(bool))
