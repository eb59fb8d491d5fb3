"""Likelihoods of the logged features under the rollouts' distribution: smoothed histograms and Bernoullis.

Per object, all rollouts × steps of a simulated feature form one histogram (time steps are
independent samples); each logged step is scored by the log-probability of its bin. Values are
clipped into [min_val, max_val] first. With ``nan_last_bin`` (the official behaviour) a NaN
sample falls into the last bin and counts in the total; without it, NaN samples are dropped.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from arma.metrics.realism.config import FeatureConfig


def bin_edges(cfg: FeatureConfig) -> Tensor:
    """The num_bins + 1 edges, computed in float32 as the official (TF) linspace does, float64 [B+1]."""
    lo, hi = np.float32(cfg.min_val), np.float32(cfg.max_val)
    step = np.float32((hi - lo) / np.float32(cfg.num_bins))
    edges = (lo + np.arange(cfg.num_bins + 1, dtype=np.float32) * step).astype(np.float32)
    edges[-1] = hi
    return torch.from_numpy(edges.astype(np.float64))


def bin_index(values: Tensor, cfg: FeatureConfig) -> Tensor:
    """Histogram bin of each value after clipping into the range; NaN goes to the last bin. int64, same shape.

    Values are rounded to float32 first, the official features' precision, so that a value the
    official code computes as exactly an edge (hand-made geometry) lands in the same bin.
    """
    edges = bin_edges(cfg)
    clipped = values.to(torch.float32).to(torch.float64).clamp(edges[0], edges[-1]).contiguous()
    index = torch.searchsorted(edges, clipped, right=True) - 1
    index = index.clamp(0, cfg.num_bins - 1)
    return torch.where(torch.isnan(values), cfg.num_bins - 1, index)


def _log_probs(sim_bins: Tensor, sim_used: Tensor, num_bins: int, pseudocount: float) -> Tensor:
    """Per-row smoothed log-probabilities of each bin. sim_bins, sim_used [E, M] -> float64 [E, B]."""
    counts = torch.zeros(sim_bins.shape[0], num_bins, dtype=torch.float64)
    counts.scatter_add_(1, sim_bins, sim_used.to(torch.float64))
    counts += pseudocount
    return counts.log() - counts.sum(dim=1, keepdim=True).log()


def histogram_log_likelihood(log_values: Tensor, sim_values: Tensor, cfg: FeatureConfig,
                             nan_last_bin: bool = True) -> Tensor:
    """Log-likelihood of each logged value. log_values [E, T], sim_values [R, E, T] -> float64 [E, T]."""
    num_rollouts, num_objects, num_steps = sim_values.shape
    sim = sim_values.permute(1, 0, 2).reshape(num_objects, num_rollouts * num_steps)  # [E, R*T]
    used = torch.ones_like(sim, dtype=torch.bool) if nan_last_bin else ~torch.isnan(sim)
    log_p = _log_probs(bin_index(sim, cfg), used, cfg.num_bins, cfg.pseudocount)  # [E, B]
    return log_p.gather(1, bin_index(log_values, cfg))


def bernoulli_log_likelihood(log_values: Tensor, sim_values: Tensor, cfg: FeatureConfig) -> Tensor:
    """Log-probability of each logged boolean under the rollouts' frequency. [E], [R, E] -> float64 [E]."""
    sim = sim_values.T.long()  # [E, R]
    log_p = _log_probs(sim, torch.ones_like(sim, dtype=torch.bool), 2, cfg.pseudocount)  # [E, 2]
    return log_p.gather(1, log_values.long()[:, None])[:, 0]


def mean_likelihood(log_likelihood: Tensor, valid: Tensor) -> float:
    """exp of the mean log-likelihood over valid entries (NaN when none is valid, as the official)."""
    total = torch.where(valid, log_likelihood, torch.zeros_like(log_likelihood)).sum()
    return float(torch.exp(total / valid.sum()))
