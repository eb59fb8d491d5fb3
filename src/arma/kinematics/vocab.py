"""Discrete control vocabulary: the joint grid of acceleration × yaw-rate bins.

Token ``i_acc * n_yaw + i_yaw`` stands for (acc_bins[i_acc], yaw_bins[i_yaw]).
Each axis always contains 0 (constant speed / straight driving). Its negative
and positive sides share the remaining bins in proportion to their extent, at
``|bound| * (i / n_side) ** power``: ``power = 1`` is uniform, larger powers are
denser near zero. The grid is a pure function of the config; nothing is pickled.
"""

from __future__ import annotations

import torch
from torch import nn

from arma.kinematics.config import VocabConfig
from arma.kinematics.ctra import ACC, YAW


def axis_bins(lo: float, hi: float, n: int, power: float) -> torch.Tensor:
    """Sorted bin centres of one axis, float64 [n], containing 0."""
    if not lo <= 0.0 <= hi or lo == hi or n < 1 or power <= 0.0:
        raise ValueError(f"need lo <= 0 <= hi, lo < hi, n >= 1, power > 0; got {lo}, {hi}, {n}, {power}")
    n_neg = round((n - 1) * -lo / (hi - lo))
    n_pos = n - 1 - n_neg
    neg = [lo * (i / n_neg) ** power for i in range(n_neg, 0, -1)]
    pos = [hi * (j / n_pos) ** power for j in range(1, n_pos + 1)]
    return torch.tensor(neg + [0.0] + pos, dtype=torch.float64)


def _nearest(bins: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """Index of the nearest of sorted ``bins`` [n] for every element of ``value``; int64."""
    mids = (0.5 * (bins[1:] + bins[:-1])).to(value.dtype)  # [n-1]
    return torch.bucketize(value.contiguous(), mids)


class ActionVocab(nn.Module):
    """Buffers-only module: ``encode`` controls to tokens (nearest bin), ``decode`` tokens to controls.

    ``persistent=False`` keeps the bins out of a parent module's state dict (they follow from its config)."""

    acc_bins: torch.Tensor
    yaw_bins: torch.Tensor

    def __init__(self, acc_bins: torch.Tensor, yaw_bins: torch.Tensor, persistent: bool = True):
        super().__init__()
        self.register_buffer("acc_bins", acc_bins.to(torch.float32), persistent=persistent)  # [n_acc]
        self.register_buffer("yaw_bins", yaw_bins.to(torch.float32), persistent=persistent)  # [n_yaw]

    @classmethod
    def from_config(cls, cfg: VocabConfig) -> ActionVocab:
        return cls(axis_bins(*cfg.acc_range, cfg.n_acc, cfg.acc_power),
                   axis_bins(*cfg.yaw_range, cfg.n_yaw, cfg.yaw_power))

    @property
    def n_acc(self) -> int:
        return int(self.acc_bins.shape[0])

    @property
    def n_yaw(self) -> int:
        return int(self.yaw_bins.shape[0])

    @property
    def size(self) -> int:
        """d_a, the number of tokens."""
        return self.n_acc * self.n_yaw

    @property
    def zero_token(self) -> int:
        """Token of (0, 0): keep speed, drive straight."""
        return int(torch.argmin(self.acc_bins.abs())) * self.n_yaw + int(torch.argmin(self.yaw_bins.abs()))

    def encode(self, acc: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
        """Token of the nearest grid point, int64 with the shape of ``acc`` and ``yaw``."""
        return _nearest(self.acc_bins, acc) * self.n_yaw + _nearest(self.yaw_bins, yaw)

    def decode(self, token: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(acc, yaw) of ``token`` (int64), in the buffers' dtype."""
        return self.acc_bins[token // self.n_yaw], self.yaw_bins[token % self.n_yaw]

    def encode_controls(self, controls: torch.Tensor) -> torch.Tensor:
        """Tokens [...] of controls [..., 2] (acc, yaw)."""
        return self.encode(controls[..., ACC], controls[..., YAW])

    def decode_controls(self, token: torch.Tensor) -> torch.Tensor:
        """Controls [..., 2] (acc, yaw) of tokens [...]."""
        return torch.stack(self.decode(token), -1)
