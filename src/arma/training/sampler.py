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
    """Batches of similar size: each window of ``batches`` × ``batch_size`` consecutive samples of a rank's share
    is sorted by ``sizes`` (e.g. agents per scene), cut into batches, and (when shuffling) the window's batches
    are put in a random order. Padding to the largest scene of a batch then costs little."""

    sizes: Sequence[int]  # one per dataset index
    batch_size: int
    batches: int  # batches per window; 0 = off


class EpochShuffleSampler(Sampler[int]):
    """Rank r of W reads positions r, r + W, ... of a permutation from ``seed + epoch`` (the identity when not
    ``shuffle``), padded by wrapping around so every rank reads ``ceil(n / W)`` samples (as torch's
    DistributedSampler), optionally bucketed by size. Lightning calls :meth:`set_epoch`; :meth:`resume_at` drops
    the part of an epoch already trained on."""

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
        share = order[rank:total:world]
        return share if self.bucketing is None else self._bucketed(share, rank)

    def _bucketed(self, share: list[int], rank: int) -> list[int]:
        """``share`` window by window: sorted by size (stable), cut into batches, batches shuffled in the window."""
        assert self.bucketing is not None
        size, window = self.bucketing.batch_size, self.bucketing.batch_size * self.bucketing.batches
        g = torch.Generator().manual_seed(self.seed + self.epoch + BUCKET_SEED_OFFSET * (rank + 1))
        out: list[int] = []
        for start in range(0, len(share), window):
            part = sorted(share[start:start + window], key=lambda i: self.bucketing.sizes[i])
            batches = [part[i:i + size] for i in range(0, len(part), size)]
            short = batches.pop() if len(batches[-1]) < size else []  # only the last window's; it stays last
            if self.shuffle:
                batches = [batches[i] for i in torch.randperm(len(batches), generator=g).tolist()]
            out.extend(i for batch in [*batches, short] for i in batch)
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
