"""Exact nearest-segment search with a k-d tree (the official code compares every point with every segment).

Each segment is represented by sample points such that, for any query point, the segment's
distance key is at least the query's distance to the segment's nearest sample minus a
``slack``. A query's k nearest samples give candidate segments; if the k-th sample is farther
than the best candidate's key plus the slack, no other segment can match or beat it, and the
answer is certified. Queries that are not certified are retried with 4 × k, up to all samples.
Ties go to the lowest segment index, as an argmin over all segments would: the answer is the
brute-force one, for a fraction of the work.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

# A key function: (query points [Q, 3], segment indices [Q, k]) -> float64 [Q, k], the distance minimised.
Key = Callable[[Tensor, Tensor], Tensor]


def segment_samples(start: np.ndarray, end: np.ndarray, spacing: float,
                    scale: tuple[float, ...] = (1.0, 1.0)) -> tuple[np.ndarray, np.ndarray, float]:
    """Samples of segments [K, D] at the centres of pieces of at most ``spacing`` -> points [M, D], segment [M], slack.

    Coordinates are multiplied by ``scale`` (e.g. (1, 1, 3) stretches altitude). Every point of a
    segment is within ``slack`` (scaled) of one of its own samples, so a query's scaled distance to
    a segment is at least its distance to the segment's nearest sample minus ``slack``.
    """
    factor = np.asarray(scale)
    a, d = start[:, :factor.size] * factor, (end - start)[:, :factor.size] * factor
    length = np.linalg.norm(d, axis=1)
    pieces = np.maximum(np.ceil(length / spacing).astype(np.int64), 1)  # [K]
    seg = np.repeat(np.arange(start.shape[0]), pieces)
    first = np.cumsum(pieces) - pieces
    frac = (np.arange(seg.shape[0]) - first[seg] + 0.5) / pieces[seg]
    slack = float(np.max(length / pieces)) / 2 if start.shape[0] else 0.0
    return a[seg] + d[seg] * frac[:, None], seg, slack


class SegmentIndex:
    """A k-d tree over segment samples answering exact nearest-segment queries for one key."""

    def __init__(self, samples: np.ndarray, sample_segment: np.ndarray, slack: float, key: Key):
        self.tree = cKDTree(samples)
        self.segment = torch.from_numpy(sample_segment)
        self.num_samples = int(samples.shape[0])
        self.slack = slack
        self.key = key

    def nearest(self, points: Tensor, k: int = 12, scale: tuple[float, ...] = (1.0, 1.0)) -> Tensor:
        """Index of the segment with the smallest key for each point (lowest index among equals).

        points [Q, 3] (their first ``len(scale)`` coordinates, times ``scale``, are looked up) -> [Q].
        """
        query = (points[:, :len(scale)] * torch.tensor(scale, dtype=points.dtype)).numpy()
        best = torch.full((points.shape[0],), -1, dtype=torch.int64)
        todo = torch.arange(points.shape[0])
        while todo.numel():
            k = min(k, self.num_samples)
            reach, sample = self.tree.query(query[todo.numpy()], k=k)
            reach, sample = np.atleast_2d(reach.T).T, np.atleast_2d(sample.T).T  # [U, k] even for k == 1
            seg = self.segment[torch.from_numpy(sample)]  # [U, k]
            value = self.key(points[todo], seg)  # [U, k]
            low = value.amin(dim=1, keepdim=True)
            choice = torch.where(value <= low, seg, torch.iinfo(torch.int64).max).amin(dim=1)
            sure = torch.from_numpy(reach[:, -1] - self.slack) > low[:, 0]
            if k == self.num_samples:
                sure[:] = True
            best[todo[sure]] = choice[sure]
            todo = todo[~sure]
            k *= 4
        return best
