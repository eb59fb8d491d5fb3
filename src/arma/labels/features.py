"""Per-frame kinematic features of the labeler (paper App. C).

Curvature comes from cubic least-squares fits in the window W_t = [t-n, t+n] (Savitzky-Golay
filters of x(t), y(t) and the unwrapped heading), shifted or shortened to stay inside the
agent's valid segment.
Sign convention: standard math, counter-clockwise (left) curvature is positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from arma.data.scene import HEADING, VX, VY, X, Y
from arma.labels.runs import find_runs, paint, run_bounds
from arma.utils.errors import UserError

CURVATURE_SOURCES = ("heading", "position")


@dataclass(frozen=True)
class Kinematics:
    """Smoothed motion of the agents (rows of the labeled subset)."""

    velocity: np.ndarray  # float64 [N, T, 2], from the cubic fit
    curvature: np.ndarray  # float64 [N, T], 1/m, left positive; 0 where slower than the trust speed
    moving: np.ndarray  # bool [N, T], fitted speed >= the curvature trust speed
    heading: np.ndarray  # float64 [N, T], unwrapped along the track
    mean_speed: np.ndarray  # float64 [N, T], mean instantaneous speed over W_t
    mean_step: np.ndarray  # float64 [N, T], mean per-frame displacement over W_t (inf if undefined)
    path: np.ndarray  # float64 [N, T], distance travelled since the first frame (m, logged positions)
    xy: np.ndarray  # float64 [N, T, 2], logged positions
    speed: np.ndarray  # float64 [N, T], logged instantaneous speed


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@lru_cache(maxsize=8)
def _derivative_filters(width: int) -> tuple[np.ndarray, np.ndarray]:
    """First / second derivative weights ``[w, j, i]`` (per sample step) of a polynomial fit.

    For a window of ``w <= width`` samples evaluated at sample ``j``, ``d1[w, j, :w] @ y`` is y' and
    ``d2[w, j, :w] @ y`` is y''; the degree is min(3, w - 1) (cubic when the window allows).
    """
    d1 = np.zeros((width + 1, width, width))
    d2 = np.zeros((width + 1, width, width))
    for w in range(2, width + 1):
        deg = min(3, w - 1)
        for j in range(w):
            u = np.arange(w, dtype=np.float64) - j
            coef = np.linalg.pinv(np.vander(u, deg + 1, increasing=True))  # [deg+1, w]
            d1[w, j, :w] = coef[1]
            if deg >= 2:
                d2[w, j, :w] = 2.0 * coef[2]
    return d1, d2


def _window_fit(values: np.ndarray, valid: np.ndarray, half: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives [N, T, C] of ``values`` [N, T, C] from polynomial fits in
    windows clipped to valid segments."""
    n, t = valid.shape
    width = 2 * half + 1
    seg_start, seg_end = run_bounds(valid)  # [N, T]
    frames = np.broadcast_to(np.arange(t), (n, t))
    w = np.where(valid, np.minimum(width, seg_end - seg_start), 0)  # [N, T]
    start = np.clip(frames - half, seg_start, np.maximum(seg_end - w, seg_start))  # [N, T]
    pos = np.where(valid, frames - start, 0)  # [N, T]
    idx = np.minimum(start[..., None] + np.arange(width), t - 1)  # [N, T, W]
    windows = values[np.arange(n)[:, None, None], idx]  # [N, T, W, C]
    d1, d2 = _derivative_filters(width)
    first = np.einsum("ntw,ntwc->ntc", d1[w, pos], windows) / dt  # [N, T, C]
    second = np.einsum("ntw,ntwc->ntc", d2[w, pos], windows) / dt ** 2  # [N, T, C]
    return first, second


def _window_mean(values: np.ndarray, valid: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mean of ``values`` [N, T] over frames [lo, hi) (each [N, T]); inf where the window is empty."""
    csum = np.zeros((values.shape[0], values.shape[1] + 1))
    csum[:, 1:] = np.cumsum(np.where(valid, values, 0.0), axis=1)
    rows = np.arange(values.shape[0])[:, None]
    count = hi - lo
    total = csum[rows, hi] - csum[rows, np.minimum(lo, hi)]
    return np.where(count > 0, total / np.maximum(count, 1), np.inf)


def kinematics(state: np.ndarray, valid: np.ndarray, dt: float, half: int, trust_speed: float,
               curvature_from: str = "heading") -> Kinematics:
    """Features of ``state`` [N, T, 9] (scene channels) with ``valid`` [N, T].

    ``curvature_from="heading"``: kappa = (d heading / dt) / speed, both from the cubic fits;
    ``"position"``: kappa = (x' y'' - y' x'') / speed^3 from the fitted positions. They agree for a
    vehicle that does not skid; the heading form is robust to trajectories that are piecewise
    linear (SUMO moves the front bumper along polyline lane shapes).
    """
    if curvature_from not in CURVATURE_SOURCES:
        raise UserError(f"labels.curvature_from={curvature_from!r}, expected one of {CURVATURE_SOURCES}")
    n, t = valid.shape
    xy = state[..., [X, Y]].astype(np.float64)  # [N, T, 2]
    raw = state[..., HEADING].astype(np.float64)
    step = np.zeros((n, t))
    both = valid[:, 1:] & valid[:, :-1]  # [N, T-1]
    step[:, 1:] = np.where(both, wrap_angle(raw[:, 1:] - raw[:, :-1]), 0.0)
    heading = raw[:, :1] + np.cumsum(step, axis=1)  # [N, T], unwrapped from the first frame's value

    d1, d2 = _window_fit(np.concatenate([xy, heading[..., None]], axis=2), valid, half, dt)  # [N, T, 3]
    vel = d1[..., :2]
    speed = np.hypot(vel[..., 0], vel[..., 1])  # [N, T]
    moving = valid & (speed >= trust_speed)
    if curvature_from == "heading":
        raw_kappa = d1[..., 2] / np.maximum(speed, trust_speed)
    else:
        raw_kappa = (vel[..., 0] * d2[..., 1] - vel[..., 1] * d2[..., 0]) / np.maximum(speed, trust_speed) ** 3
    curvature = np.where(moving, raw_kappa, 0.0)

    seg_start, seg_end = run_bounds(valid)
    frames = np.arange(t)
    lo = np.maximum(frames - half, seg_start)  # [N, T]
    hi = np.minimum(frames + half + 1, seg_end)
    inst_speed = np.hypot(state[..., VX], state[..., VY]).astype(np.float64)
    mean_speed = _window_mean(inst_speed, valid, lo, hi)
    disp = np.zeros((n, t))
    disp[:, :-1] = np.where(both, np.hypot(*(xy[:, 1:] - xy[:, :-1]).transpose(2, 0, 1)), 0.0)
    mean_step = _window_mean(disp, valid, lo, np.maximum(hi - 1, lo))  # pairs (i, i+1) inside W_t
    path = np.zeros((n, t))
    path[:, 1:] = np.cumsum(disp[:, :-1], axis=1)
    return Kinematics(vel, curvature, moving, heading, mean_speed, mean_step, path, xy, inst_speed)


def stationary_mask(kin: Kinematics, valid: np.ndarray, eps_v: float, eps_s: float, min_frames: int) -> np.ndarray:
    """Paper's stationary rule, mean speed < eps_v or mean step < eps_s over W_t, or a stop: logged speed < eps_v,
    widened around its frames to ``min_frames`` when it is shorter (a car that halts for 0.1-0.4 s at a stop sign,
    or amid creeping traffic, whose window mean the moving frames around it lift above eps_v). Bool [N, T]."""
    slow = valid & (kin.speed < eps_v)
    runs = find_runs(slow)
    agent, start, end = runs.agent[runs.value], runs.start[runs.value], runs.end[runs.value]
    pad = np.maximum(min_frames - (end - start), 0)
    held = paint(slow.shape, agent, start - pad // 2, end + pad - pad // 2)
    return valid & ((kin.mean_speed < eps_v) | (kin.mean_step < eps_s) | held)
