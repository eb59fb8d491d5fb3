"""Run independent shard jobs over worker processes with a progress bar."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from tqdm import tqdm

J = TypeVar("J")


def run_jobs(fn: Callable[[J], dict[str, Any]], jobs: Sequence[J], num_workers: int,
             desc: str) -> list[dict[str, Any]]:
    """Apply ``fn`` to every job (in worker processes when ``num_workers > 1``), results in job order."""
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc=desc, unit="shard", dynamic_ncols=True)
    if num_workers <= 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            results[i] = fn(job)
            bar.update()
    else:
        ctx = mp.get_context("fork")
        with ctx.Pool(min(num_workers, len(jobs)), maxtasksperchild=8) as pool:
            for i, res in pool.imap_unordered(_indexed, [(fn, i, job) for i, job in enumerate(jobs)]):
                results[i] = res
                bar.update()
    bar.close()
    return [r for r in results if r is not None]


def _indexed(args: tuple[Callable[[Any], dict[str, Any]], int, Any]) -> tuple[int, dict[str, Any]]:
    fn, i, job = args
    return i, fn(job)
