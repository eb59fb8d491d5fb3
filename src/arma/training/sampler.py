"""Seeded, rank-aware sampling: the order depends only on (seed, epoch), each DDP rank reads a disjoint share,
and a resumed run can skip the part of an epoch it has already trained on."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence, Sized
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch.utils.data import Sampler

BUCKET_SEED_OFFSET = 1_000_003  # keeps the batch-order stream apart from the permutation's seeds


def rank_and_world() -> tuple[int, int]:
    """(rank, world size) of the default process group, (0, 1) without one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


@dataclass(frozen=True)
class Bucketing:
    """Batches of similar size: each window of ``batches`` × ``batch_size`` × W consecutive samples of the epoch's
    order (W ranks) is sorted by ``sizes`` (e.g. agents per scene) and cut into steps of W × ``batch_size``; (when
    shuffling) the window's steps are put in a random order, the same on every rank, and rank r reads samples
    r, r + W, ... of each step. Padding to the largest scene of a batch then costs little, and the W ranks of
    a DDP step train on batches of about the same size, so none waits long for the others at the all-reduce."""

    sizes: Sequence[int]  # one per dataset index
    batch_size: int
    batches: int  # batches per window; 0 = off


class EpochShuffleSampler(Sampler[int]):
    """Rank r of W reads positions r, r + W, ... of a permutation from ``seed + epoch`` (the identity when not
    ``shuffle``), padded by wrapping around so every rank reads ``ceil(n / W)`` samples (as torch's
    DistributedSampler), or, bucketed by size, its share of each step of the bucketed order (:class:`Bucketing`).
    Lightning calls :meth:`set_epoch`; :meth:`resume_at` drops the part of an epoch already trained on."""

    def __init__(self, data: Sized, seed: int, shuffle: bool = True, rank: int | None = None,
                 world: int | None = None, bucketing: Bucketing | None = None):
        self.n = len(data)
        self.fixed_rank = None if rank is None or world is None else (rank, world)  # else the process group's
        self.seed = seed
        self.shuffle = shuffle
        self.bucketing = bucketing if bucketing is not None and bucketing.batches > 0 else None
        if self.bucketing is not None and len(self.bucketing.sizes) != self.n:
            raise ValueError(f"bucketing has {len(self.bucketing.sizes)} sizes for {self.n} samples")
        self.epoch = 0
        self._resume: tuple[int, int] | None = None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def resume_at(self, epoch: int, samples: int) -> None:
        """The pass of ``epoch`` starts ``samples`` samples into this rank's share (mid-epoch resume)."""
        self._resume = (epoch, samples)

    def indices(self) -> list[int]:
        """This rank's share of the current epoch, in order."""
        rank, world = self.rank_and_world()
        if self.shuffle:
            order = torch.randperm(self.n, generator=torch.Generator().manual_seed(self.seed + self.epoch)).tolist()
        else:
            order = list(range(self.n))
        total = math.ceil(self.n / world) * world
        order = (order * math.ceil(total / max(self.n, 1)))[:total]
        if self.bucketing is not None:
            return self._bucketed(order, rank, world)
        return order[rank:total:world]

    def _bucketed(self, order: list[int], rank: int, world: int) -> list[int]:
        """Rank ``rank``'s share of ``order`` (padded to a multiple of ``world``), window by window: sorted by size
        (stable), cut into steps of ``world`` batches, the steps shuffled in the window (one stream for all ranks),
        every rank taking every ``world``-th sample of a step. With one rank: sorted cuts, batches shuffled."""
        assert self.bucketing is not None
        step = self.bucketing.batch_size * world
        window = step * self.bucketing.batches
        g = torch.Generator().manual_seed(self.seed + self.epoch + BUCKET_SEED_OFFSET)
        out: list[int] = []
        for start in range(0, len(order), window):
            part = sorted(order[start:start + window], key=lambda i: self.bucketing.sizes[i])
            steps = [part[i:i + step] for i in range(0, len(part), step)]
            short = steps.pop() if len(steps[-1]) < step else []  # only the last window's; it stays last
            if self.shuffle:
                steps = [steps[i] for i in torch.randperm(len(steps), generator=g).tolist()]
            out.extend(i for samples in [*steps, short] for i in samples[rank::world])
        return out

    def __iter__(self) -> Iterator[int]:
        skip = 0
        if self._resume is not None and self._resume[0] == self.epoch:
            skip, self._resume = self._resume[1], None
        return iter(self.indices()[skip:])

    def rank_and_world(self) -> tuple[int, int]:
        return self.fixed_rank or rank_and_world()

    def __len__(self) -> int:
        return math.ceil(self.n / self.rank_and_world()[1])
