"""Training throughput (agent-frames/s): the reference path against each speed option and the CPU defaults, and
DDP with 2 processes against 1, all measured side by side in one run.

Every configuration runs `train.py` (foundation stage, default model sizes) twice, for W and W + M batches without
validation; the data order is seeded, so both runs train on the same first W batches and the difference is
exactly batches W .. W + M: its rate excludes start-up, compilation and warm-up (a one-batch run before each pair
fills inductor's kernel cache, which a new dtype such as bf16 would otherwise fill during the first of the two).
The ladder adds one option at a time to the reference (eager kernels, dropout 0.1, plain shuffled batches = the
defaults before the speed work):
`speed.compile=true`, `model.dropout=0.0`, `loader.bucket_batches=16` (= today's defaults), and optionally
`trainer.precision=bf16-mixed`. The DDP part compares, at the defaults, 2 processes × 1 thread with 1 process ×
1 thread (scaling efficiency, goal >= 1.6x) and with 1 process × 2 threads.

    .venv/bin/python benchmarks/train_throughput.py [--warmup 3] [--measure 6] [--bf16] [--no-ddp | --ddp-only]
        [override ...]

Default overrides: data=sumo (after `python prepare.py data=sumo`) loader.batch_size=8 (the batch every figure in
the README was measured with; train.py's CPU default is 4).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from _record import write_record

from arma.utils.env import without_ddp_env

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ["speed.compile=false", "model.dropout=0.1", "loader.bucket_batches=0"]
LADDER = [("reference (eager, dropout 0.1, unbucketed)", REFERENCE),
          ("+ speed.compile=true", ["speed.compile=true", "model.dropout=0.1", "loader.bucket_batches=0"]),
          ("+ model.dropout=0.0", ["speed.compile=true", "model.dropout=0.0", "loader.bucket_batches=0"]),
          ("+ loader.bucket_batches=16 (defaults)", [])]
BF16 = ("+ trainer.precision=bf16-mixed", ["+trainer.precision=bf16-mixed"])


@dataclass(frozen=True)
class Run:
    agent_frames: float
    seconds: float


def train_run(overrides: list[str], batches: int, trainer: str, threads: int | None) -> Run:
    """One train.py run of ``batches`` batches; agent-frames and training seconds summed / maxed over ranks."""
    env = without_ddp_env()
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    with tempfile.TemporaryDirectory(prefix="arma-train-bench-") as tmp:
        cmd = [sys.executable, str(ROOT / "train.py"), *overrides, f"trainer={trainer}", f"hydra.run.dir={tmp}",
               "trainer.max_epochs=1", f"trainer.limit_train_batches={batches}", "trainer.limit_val_batches=0",
               "logger=csv", "~callbacks.rich_progress_bar", "callbacks.model_checkpoint.monitor=null"]
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(proc.stderr[-4000:])
        out = Path(tmp)
        metrics = [json.loads(p.read_text()) for p in sorted(out.glob("metrics.rank*.json")) or [out / "metrics.json"]]
    return Run(sum(m["fit"]["train/agent_frames"] for m in metrics), max(m["train_seconds"] for m in metrics))


def marginal_rate(overrides: list[str], warmup: int, measure: int, trainer: str = "cpu",
                  threads: int | None = None) -> float:
    """Agent-frames/s of batches warmup .. warmup + measure (the difference of two runs).

    A one-batch run first fills inductor's on-disk kernel cache for this configuration (a new dtype, such as
    bf16's, compiles anew), so neither measured run pays for compiling and the difference is training alone.
    """
    train_run(overrides, 1, trainer, threads)
    short = train_run(overrides, warmup, trainer, threads)
    long = train_run(overrides, warmup + measure, trainer, threads)
    return (long.agent_frames - short.agent_frames) / (long.seconds - short.seconds)


def parse() -> tuple[argparse.Namespace, list[str]]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--warmup", type=int, default=3, help="batches before the measured ones (W)")
    p.add_argument("--measure", type=int, default=6, help="measured batches (M)")
    p.add_argument("--bf16", action="store_true", help="also measure trainer.precision=bf16-mixed on the defaults")
    p.add_argument("--no-ddp", action="store_true", help="skip the DDP comparison")
    p.add_argument("--ddp-only", action="store_true",
                   help="only the DDP comparison: the defaults with 1 process x 2 threads, 1 x 1 and 2 x 1")
    args, overrides = p.parse_known_args()
    return args, overrides or ["data=sumo", "loader.batch_size=8"]


def ladder_rates(base: list[str], args: argparse.Namespace) -> float:
    """Print the ladder's rates (each against the reference); returns the CPU defaults' rate."""
    ladder = LADDER + ([BF16] if args.bf16 else [])
    rates: dict[str, float] = {}
    for name, extra in ladder:
        rates[name] = marginal_rate([*base, *extra], args.warmup, args.measure)
        print(f"{name:44s} {rates[name]:8.0f} agent-frames/s  {rates[name] / rates[LADDER[0][0]]:5.2f}x reference")
    defaults = rates[LADDER[-1][0]]
    print(f"CPU defaults vs reference: {defaults / rates[LADDER[0][0]]:.2f}x")
    return defaults


def main() -> None:
    args, base = parse()
    print(f"data/overrides: {' '.join(base)}; batches {args.warmup} + {args.measure} measured, 1 process, 2 threads")
    if args.ddp_only:
        defaults = marginal_rate(base, args.warmup, args.measure)
        print(f"{'1 process x 2 threads (defaults)':44s} {defaults:8.0f} agent-frames/s")
    else:
        defaults = ladder_rates(base, args)
    if args.no_ddp:
        return
    one_thread = marginal_rate(base, args.warmup, args.measure, threads=1)
    ddp = marginal_rate(base, args.warmup, args.measure, trainer="ddp_cpu")
    print(f"{'1 process x 1 thread':44s} {one_thread:8.0f} agent-frames/s")
    print(f"{'2 processes x 1 thread (DDP)':44s} {ddp:8.0f} agent-frames/s")
    print(f"DDP scaling: {ddp / one_thread:.2f}x vs 1 process x 1 thread (goal 1.6x), {ddp / defaults:.2f}x vs 1 "
          f"process x 2 threads")
    write_record("train_throughput", {"defaults (agent-frames/s)": defaults, "1 thread (agent-frames/s)": one_thread,
                                      "DDP 2 x 1 thread (agent-frames/s)": ddp, "DDP vs 1 thread": ddp / one_thread})


if __name__ == "__main__":
    main()
