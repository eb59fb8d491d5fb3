"""What two processes can gain over one on this machine: the ceiling behind the DDP figure of train_throughput.py.

Each kernel runs in one process with one torch thread for ``--seconds``, then in two such processes at once
(started together behind a barrier); the ratio is the two processes' summed work rate over the one process's.
Kernels: ``compute`` (128 × 128 fp32 matmuls, resident in each core's L2 cache: the FP units alone),
``stream`` (an in-place add over 256 MB: memory bandwidth), and ``attention`` (a forward + backward of a
64-wide attention block over 4 096 tokens in chunks, a training step's own mix). A compute ratio near 2 says the
two vCPUs are separate cores; a stream ratio well under it says the memory bus is shared, a bound on any
memory-heavy work.

    .venv/bin/python benchmarks/core_scaling.py [--seconds 8]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from collections.abc import Callable
from multiprocessing.synchronize import Barrier

import torch
from _record import write_record

Kernel = Callable[[], Callable[[], float]]  # builds its tensors; its call does one unit of work, returns the amount


def compute() -> Callable[[], float]:
    a, b = torch.randn(128, 128), torch.randn(128, 128)
    out = torch.empty(128, 128)

    def run() -> float:
        for _ in range(64):
            torch.mm(a, b, out=out)
        return 64 * 2 * 128**3 / 1e9  # GFLOP

    return run


def stream() -> Callable[[], float]:
    x = torch.zeros(64 * 2**20)  # 256 MB fp32

    def run() -> float:
        x.add_(1.0)
        return 2 * x.numel() * 4 / 1e9  # GB read + written

    return run


def attention() -> Callable[[], float]:
    block = torch.nn.MultiheadAttention(64, 4, batch_first=True)
    mlp = torch.nn.Sequential(torch.nn.Linear(64, 256), torch.nn.GELU(), torch.nn.Linear(256, 64))
    x = torch.randn(64, 64, 64, requires_grad=True)  # [chunks, tokens, D]: 4 096 tokens

    def run() -> float:
        y = block(x, x, x, need_weights=False)[0]
        mlp(y).sum().backward()
        return 1.0  # one step

    return run


KERNELS: dict[str, tuple[Kernel, str]] = {"compute": (compute, "GFLOP/s"), "stream": (stream, "GB/s"),
                                          "attention": (attention, "steps/s")}


def worker(name: str, seconds: float, barrier: Barrier | None, out: mp.Queue) -> None:
    """Work rate of one process, one thread, over ``seconds`` after a warm-up call."""
    torch.set_num_threads(1)
    run = KERNELS[name][0]()
    run()
    if barrier is not None:
        barrier.wait()
    done, start = 0.0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        done += run()
    out.put(done / (time.perf_counter() - start))


def rate(name: str, processes: int, seconds: float) -> float:
    """Summed work rate of ``processes`` processes running the kernel at once."""
    ctx = mp.get_context("spawn")
    out: mp.Queue = ctx.Queue()
    barrier = ctx.Barrier(processes) if processes > 1 else None
    procs = [ctx.Process(target=worker, args=(name, seconds, barrier, out)) for _ in range(processes)]
    for p in procs:
        p.start()
    rates = [out.get(timeout=10 * seconds + 120) for _ in procs]  # a crashed worker fails, not hangs
    for p in procs:
        p.join()
    return sum(rates)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--kernels", nargs="+", default=list(KERNELS), choices=list(KERNELS))
    args = p.parse_args()
    print(f"{'kernel':<10} {'1 process':>17} {'2 processes':>17} {'ratio':>7}")
    figures: dict[str, float] = {}
    for name in args.kernels:
        one, two = rate(name, 1, args.seconds), rate(name, 2, args.seconds)
        unit = KERNELS[name][1]
        print(f"{name:<10} {one:>9.2f} {unit:<7} {two:>9.2f} {unit:<7} {two / one:>6.2f}x")
        figures |= {f"{name} 1 process ({unit})": one, f"{name} 2 processes ({unit})": two, f"{name} ratio": two / one}
    write_record("core_scaling", figures)


if __name__ == "__main__":
    main()
