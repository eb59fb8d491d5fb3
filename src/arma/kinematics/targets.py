"""What the rolling-horizon fit aims at: valid segments and per-frame target states.

A segment is a maximal run of consecutive valid frames; the fit never looks
across a gap and re-initialises from the log at every segment start. Targets
are (x, y, θ, v) per frame. Vehicles use the logged pose and speed. Types in
``displacement_types`` (noisy tracks: pedestrians, cyclists) use the windowed
mean position and the velocity of their smoothed displacement instead (a
pedestrian's logged heading is mostly noise); below ``min_speed`` that gives no
heading, so the nearest moving heading of the segment is held (the earlier one
first, else the next one, else the logged heading at the segment start).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arma.kinematics.config import InferenceConfig
from arma.kinematics.tracks import AgentTracks


@dataclass
class Segments:
    """First and last frame of the valid run containing each frame (-1 / T at invalid frames)."""

    start: np.ndarray  # int64 [R, T]
    end: np.ndarray  # int64 [R, T]


def segments(valid: np.ndarray) -> Segments:
    """Segment bounds of ``valid`` [R, T]."""
    r, t = valid.shape
    frames = np.broadcast_to(np.arange(t), (r, t))
    prev = np.pad(valid[:, :-1], ((0, 0), (1, 0)))  # [R, T], valid at t-1
    nxt = np.pad(valid[:, 1:], ((0, 0), (0, 1)))  # [R, T], valid at t+1
    start = np.maximum.accumulate(np.where(valid & ~prev, frames, -1), axis=1)
    end = np.minimum.accumulate(np.where(valid & ~nxt, frames, t)[:, ::-1], axis=1)[:, ::-1]
    return Segments(start=np.where(valid, start, -1), end=np.where(valid, end, t))


def _rows_take(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[r, idx[r, t]]`` for a [R, T, ...] and idx [R, T]."""
    extra = a.ndim - idx.ndim
    return np.take_along_axis(a, idx.reshape(idx.shape + (1,) * extra), axis=1)


def displacement_velocity(tracks: AgentTracks, seg: Segments, half_window: int, dt: float
                          ) -> tuple[np.ndarray, np.ndarray]:
    """(heading, speed) [R, T] of the secant over ±half_window frames, clipped to the segment.

    Single-frame segments keep their logged heading and speed.
    """
    t = tracks.num_steps
    frames = np.arange(t)[None, :]
    lo = np.clip(np.maximum(frames - half_window, seg.start), 0, t - 1)  # [R, T]
    hi = np.clip(np.minimum(frames + half_window, seg.end), 0, t - 1)  # [R, T]
    span = (hi - lo) * dt  # [R, T]
    disp = _rows_take(tracks.position, hi) - _rows_take(tracks.position, lo)  # [R, T, 2]
    has_span = span > 0
    vel = disp / np.where(has_span, span, 1.0)[..., None]
    heading = np.where(has_span, np.arctan2(vel[..., 1], vel[..., 0]), tracks.heading)
    speed = np.where(has_span, np.hypot(vel[..., 0], vel[..., 1]), tracks.speed)
    return heading, speed


def smoothed_position(tracks: AgentTracks, seg: Segments, half_window: int) -> np.ndarray:
    """Mean position [R, T, 2] over ±h frames, h = half_window shrunk to stay centred in the segment
    (a one-sided mean would lag behind a moving agent at the segment ends)."""
    t = tracks.num_steps
    frames = np.arange(t)[None, :]
    half = np.clip(np.minimum(np.minimum(frames - seg.start, seg.end - frames), half_window), 0, None)  # [R, T]
    lo = np.clip(frames - half, 0, t - 1)  # [R, T]
    hi = np.clip(frames + half, 0, t - 1)  # [R, T]
    position = np.where(tracks.valid[..., None], tracks.position, 0.0)
    csum = np.pad(np.cumsum(position, axis=1), ((0, 0), (1, 0), (0, 0)))  # [R, T+1, 2]
    total = _rows_take(csum, hi + 1) - _rows_take(csum, lo)
    return total / np.maximum(hi - lo + 1, 1)[..., None]


def held_heading(heading: np.ndarray, moving: np.ndarray, fallback: np.ndarray, seg: Segments) -> np.ndarray:
    """``heading`` [R, T] where ``moving``, else the segment's previous, else next moving one, else ``fallback``."""
    t = heading.shape[1]
    frames = np.broadcast_to(np.arange(t), heading.shape)
    before = np.maximum.accumulate(np.where(moving, frames, -1), axis=1)  # [R, T]
    after = np.minimum.accumulate(np.where(moving, frames, t)[:, ::-1], axis=1)[:, ::-1]  # [R, T]
    use_before = before >= seg.start
    use_after = ~use_before & (after <= seg.end)
    source = np.where(use_before, before, np.where(use_after, after, 0)).clip(0, t - 1)
    return np.where(use_before | use_after, _rows_take(heading, source), fallback)


def target_states(tracks: AgentTracks, seg: Segments, cfg: InferenceConfig, dt: float) -> np.ndarray:
    """Per-frame targets (x, y, θ, v), float64 [R, T, 4]; rows are flat tracks."""
    disp_heading, disp_speed = displacement_velocity(tracks, seg, cfg.displacement_half_window, dt)
    start_heading = _rows_take(tracks.heading, seg.start.clip(0))  # [R, T]
    smooth_heading = held_heading(disp_heading, tracks.valid & (disp_speed > cfg.min_speed), start_heading, seg)
    use_disp = np.isin(tracks.agent_type, cfg.displacement_types)[:, None]  # [R, 1]
    heading = np.where(use_disp, smooth_heading, tracks.heading)
    speed = np.where(use_disp, disp_speed, tracks.speed)
    position = np.where(use_disp[..., None], smoothed_position(tracks, seg, cfg.displacement_half_window),
                        tracks.position)
    out = np.concatenate([position, heading[..., None], speed[..., None]], axis=-1)
    return np.where(tracks.valid[..., None], out, 0.0)
