"""Run-length views of per-frame arrays ``[N, T]`` and flicker suppression."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Runs:
    """Maximal runs of equal values, row-major: ``agent[r]`` holds ``value[r]`` on ``[start[r], end[r])``."""

    agent: np.ndarray  # int64 [R]
    start: np.ndarray  # int64 [R]
    end: np.ndarray  # int64 [R], exclusive
    value: np.ndarray  # [R]

    @property
    def length(self) -> np.ndarray:
        return self.end - self.start  # [R]


def find_runs(values: np.ndarray) -> Runs:
    """Runs of ``values`` [N, T] along time; a run never spans two agents."""
    n, t = values.shape
    new = np.ones((n, t), bool)  # [N, T]
    new[:, 1:] = values[:, 1:] != values[:, :-1]
    first = np.flatnonzero(new)  # [R], flat index of each run's first frame
    last = np.append(first[1:], n * t)  # [R], flat index after each run
    agent, start = np.divmod(first, t)
    return Runs(agent, start, start + (last - first), values.reshape(-1)[first])


def run_bounds(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every frame, the ``[start, end)`` of the run of ``mask`` [N, T] holding it (both [N, T])."""
    runs = find_runs(mask)
    length = runs.length
    shape = mask.shape
    return np.repeat(runs.start, length).reshape(shape), np.repeat(runs.end, length).reshape(shape)


def paint(shape: tuple[int, int], agent: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Bool [N, T], true on the frames ``[start, end)`` of each span (all [R])."""
    marks = np.zeros((shape[0], shape[1] + 1), np.int32)  # [N, T+1]
    np.add.at(marks, (agent, np.clip(start, 0, shape[1])), 1)
    np.add.at(marks, (agent, np.clip(end, 0, shape[1])), -1)
    return np.cumsum(marks, axis=1)[:, :-1] > 0


def suppress_short_runs(labels: np.ndarray, min_len: int, protected: int, passes: int = 8) -> np.ndarray:
    """Merge runs shorter than ``min_len`` frames into a neighbour; runs of ``protected`` stay put.

    A short run takes its neighbours' label when both agree, else the longer neighbour's (the
    earlier one on ties); ``protected`` runs (IGNORE) are never a neighbour to copy. Each pass merges
    the short runs no longer than their neighbours; up to ``passes`` passes collapse chains.
    """
    out = labels.copy()  # [N, T]
    for _ in range(passes):
        runs = find_runs(out)
        short = (runs.length < min_len) & (runs.value != protected)  # [R]
        if not short.any():
            break
        r = runs.length.shape[0]
        prev = np.arange(r) - 1
        nxt = np.arange(r) + 1
        has_prev = (prev >= 0) & (runs.agent[np.maximum(prev, 0)] == runs.agent)
        has_next = (nxt < r) & (runs.agent[np.minimum(nxt, r - 1)] == runs.agent)
        prev, nxt = np.maximum(prev, 0), np.minimum(nxt, r - 1)
        has_prev &= runs.value[prev] != protected
        has_next &= runs.value[nxt] != protected
        prev_len = np.where(has_prev, runs.length[prev], -1)
        next_len = np.where(has_next, runs.length[nxt], -1)
        take_next = (next_len > prev_len) & ~(has_prev & has_next & (runs.value[prev] == runs.value[nxt]))
        new_value = np.where(take_next, runs.value[nxt], runs.value[prev])
        shortest = (runs.length <= np.where(has_prev, runs.length[prev], 1 << 30)) & \
            (runs.length <= np.where(has_next, runs.length[nxt], 1 << 30))  # merge the shortest first
        change = short & shortest & (has_prev | has_next) & (new_value != runs.value)
        if not change.any():
            break
        value = np.where(change, new_value, runs.value).astype(out.dtype)
        out = np.repeat(value, runs.length).reshape(out.shape)
    return out


def bridge(mask: np.ndarray, gap: np.ndarray) -> np.ndarray:
    """``mask`` [N, T] plus the stretches of ``gap`` frames that lie between two ``mask`` frames."""
    n, t = mask.shape
    frames = np.broadcast_to(np.arange(t), (n, t))
    solid = ~gap | mask
    rows = np.arange(n)[:, None]
    before = np.maximum.accumulate(np.where(solid, frames, -1), axis=1)  # [N, T], last solid frame
    after = np.minimum.accumulate(np.where(solid, frames, t)[:, ::-1], axis=1)[:, ::-1]  # next solid
    inside = (before >= 0) & (after < t)
    return mask | (inside & mask[rows, np.maximum(before, 0)] & mask[rows, np.minimum(after, t - 1)])
