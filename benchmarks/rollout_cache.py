"""Cached vs full-recompute closed-loop rollout (one run, one machine, same model, scene and seed).

Default scene: 1 scene × 32 rollouts, 32 agents, 200 polylines of 20 points, D = 64, L_env = L_time = 3,
d_a = 825, 80 steps after 11 history frames. The full-recompute side is slow (step t re-runs the map
and frames 0..t), so by default it is not run for all 80 steps: its first ``--full-steps`` steps are
run (and checked to sample the cached run's tokens), and the cost of single full-recompute steps is
measured at the ``--probe-frames`` step frames (a one-step full-recompute rollout whose current frame
is t does exactly step t's work); the 80-step time is the sum of those costs interpolated linearly
over t. ``--full-steps 80`` measures it all instead. The cached rollout is timed before and after the
full-recompute runs (the machine may be shared); both ratios are printed. The cached reference is the engine as
first built (eager kernels, history frames fused once per rollout); the fast path fuses the history once per
scene (``RolloutConfig.share_history``), then also compiles the pairwise kernels; tokens are compared with the
reference's. ``--reference-src`` runs the reference with another checkout's code instead (in a subprocess, on the same
scene and weights): the engine as it was at that commit, e.g. before the speed work,

    git worktree add /tmp/arma-base 99e7fb8
    .venv/bin/python benchmarks/rollout_cache.py --skip-full --reference-src /tmp/arma-base/src

    .venv/bin/python benchmarks/rollout_cache.py [--full-steps 4] [--probe-frames 10 50 89] [--threads 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from _record import write_record

from arma.models import FoundationModel, ModelBatch, ModelConfig
from arma.models.random_batch import RandomSceneSizes, random_batch
from arma.rollout import RolloutConfig, RolloutEngine
from arma.rollout.euler import control_table, euler_step_fn

N_ACC, N_YAW = 25, 33  # d_a = 825, as conf/tokens/ctra.yaml
ACC_MAX, YAW_MAX = 6.0, 1.6  # m/s², rad/s


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=32)
    p.add_argument("--rollouts", type=int, default=32)
    p.add_argument("--polylines", type=int, default=200)
    p.add_argument("--points", type=int, default=20)
    p.add_argument("--steps", type=int, default=80)
    p.add_argument("--current", type=int, default=10)
    p.add_argument("--full-steps", type=int, default=4, help="steps run in full-recompute mode")
    p.add_argument("--probe-frames", type=int, nargs="+", default=[10, 50, 89],
                   help="step frames t whose full-recompute cost is measured (one step each)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--skip-full", action="store_true", help="only the cached engine: reference vs fast path")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--reference-src", type=Path, default=None,
                   help="run the reference engine from this source tree (another checkout's src/) in a subprocess")
    p.add_argument("--reference-only", type=Path, default=None, help=argparse.SUPPRESS)  # the subprocess's output
    return p.parse_args()


def known_fields(cls: type, values: dict[str, object]) -> dict[str, object]:
    """``values`` restricted to the dataclass fields ``cls`` has (an older checkout's configs lack newer keys)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in values.items() if k in names}


def timed_rollout(model: FoundationModel, batch: ModelBatch, args: argparse.Namespace, steps: int,
                  full: bool, current: int | None = None, share: bool = False) -> tuple[float, torch.Tensor]:
    """Seconds for one rollout run, and its tokens [B, R, N, steps] (``share``: the history fused once per scene)."""
    cfg = RolloutConfig(**known_fields(RolloutConfig, dict(
        num_rollouts=args.rollouts, num_steps=steps, share_history=share,
        current_index=args.current if current is None else current, full_recompute=full)))
    step_fn = euler_step_fn(control_table(N_ACC, N_YAW, ACC_MAX, YAW_MAX), dt=model.cfg.dt)
    engine = RolloutEngine(model, step_fn, cfg)
    start = time.perf_counter()
    out = engine.run(batch, generator=torch.Generator().manual_seed(args.seed))
    return time.perf_counter() - start, out.tokens


def interpolated_total(costs: dict[int, float], frames: range) -> float:
    """Sum over ``frames`` of the step costs measured at a few frames, linearly interpolated between them."""
    known = torch.tensor(sorted(costs), dtype=torch.float64)
    values = torch.tensor([costs[t] for t in sorted(costs)], dtype=torch.float64)
    total = 0.0
    for t in frames:
        i = int(torch.searchsorted(known, torch.tensor(float(t), dtype=torch.float64)).clamp(1, len(known) - 1))
        w = (t - known[i - 1]) / (known[i] - known[i - 1])
        total += float(values[i - 1] + w * (values[i] - values[i - 1]))
    return total


def fast_path(model: FoundationModel, batch: ModelBatch, args: argparse.Namespace, reference: float,
              reference_tokens: torch.Tensor) -> None:
    """The cached engine with the history fused once per scene (``share_history``), then also with the compiled
    kernels (speed.compile=true, the evaluation's defaults), against the reference run above."""
    from arma.models.fast import compiled_kernels  # here: a --reference-src checkout may predate it

    shared, shared_tokens = timed_rollout(model, batch, args, args.steps, full=False, share=True)
    print(f"cached, shared history   {args.steps:3d} steps: {shared:8.2f} s ({1e3 * shared / args.steps:.0f} ms/step): "
          f"{reference / shared:.2f}x the reference; {_same(shared_tokens, reference_tokens)}")
    with compiled_kernels() as active:
        if not active:
            print("fast path: torch.compile unavailable here, skipped")
            return
        timed_rollout(model, batch, args, 2, full=False, share=True)  # compiles the inference graphs
        fast, tokens = timed_rollout(model, batch, args, args.steps, full=False, share=True)
    print(f"cached, shared + compiled {args.steps:3d} steps: {fast:7.2f} s ({1e3 * fast / args.steps:.0f} ms/step): "
          f"{reference / fast:.2f}x the reference; {_same(tokens, reference_tokens)}")


def _same(tokens: torch.Tensor, reference: torch.Tensor) -> str:
    share = (tokens == reference).double().mean().item()
    return f"sampled tokens equal: {torch.equal(tokens, reference)} ({100 * share:.2f} %)"


def scene(args: argparse.Namespace) -> tuple[FoundationModel, ModelBatch]:
    """The benchmark's model (seeded weights) and scene."""
    frames = args.current + 1 + args.steps
    cfg = ModelConfig(**known_fields(ModelConfig, dict(
        d_model=64, num_heads=4, num_env_layers=3, num_time_layers=3, d_a=N_ACC * N_YAW, map_points=args.points,
        dropout=0.0, max_frames=frames, map_neighbors=0, agent_feature_frequencies=0,
        prev_token=False)))  # the README figures' model
    torch.manual_seed(args.seed)
    model = FoundationModel(cfg).eval()
    sizes = RandomSceneSizes(scenes=1, agents=args.agents, frames=frames, polylines=args.polylines,
                             points=args.points, attr_dim=cfg.map_attr_dim, valid_share=1.0)
    return model, random_batch(sizes, seed=args.seed)


def reference_run(model: FoundationModel, batch: ModelBatch, args: argparse.Namespace) -> tuple[float, torch.Tensor]:
    """The reference cached run (eager, history per rollout), here or with ``--reference-src``'s code."""
    if args.reference_src is None:
        timed_rollout(model, batch, args, 1, full=False)  # warm-up
        return timed_rollout(model, batch, args, args.steps, full=False)
    with tempfile.TemporaryDirectory(prefix="arma-rollout-ref-") as tmp:
        out = Path(tmp) / "reference.pt"
        env = {**os.environ, "PYTHONPATH": str(args.reference_src.resolve())}
        subprocess.run([sys.executable, __file__, *sys.argv[1:], "--reference-only", str(out)], env=env, check=True)
        result = torch.load(out)
    return result["seconds"], result["tokens"]


def main() -> None:
    args = parse()
    torch.set_num_threads(args.threads)
    model, batch = scene(args)
    if args.reference_only is not None:  # the subprocess of --reference-src
        args.reference_src = None
        seconds, tokens = reference_run(model, batch, args)
        torch.save({"seconds": seconds, "tokens": tokens}, args.reference_only)
        return
    cfg = model.cfg
    print(f"scene: {args.agents} agents x {args.rollouts} rollouts, {args.polylines} polylines x {args.points} "
          f"points; D={cfg.d_model}, heads={cfg.num_heads}, L_env={cfg.num_env_layers}, "
          f"L_time={cfg.num_time_layers}, d_a={cfg.d_a}; {args.steps} steps; threads={args.threads}")
    cached, cached_tokens = reference_run(model, batch, args)
    where = "this checkout" if args.reference_src is None else f"code of {args.reference_src}"
    print(f"cached (reference: eager, history fused per rollout; {where}) {args.steps:3d} steps: {cached:8.2f} s "
          f"measured ({1e3 * cached / args.steps:.0f} ms/step)")
    fast_path(model, batch, args, cached, cached_tokens)
    if args.skip_full:
        return
    full, tokens = timed_rollout(model, batch, args, args.full_steps, full=True)
    same = torch.equal(tokens, cached_tokens[..., :args.full_steps])
    print(f"full recompute  {args.full_steps:3d} steps: {full:8.2f} s measured (tokens equal to cached: {same})")
    if args.full_steps < args.steps:
        costs = {t: timed_rollout(model, batch, args, 1, full=True, current=t)[0] for t in args.probe_frames}
        print("full recompute, one step at frame t: " + ", ".join(f"t={t}: {c:.2f} s" for t, c in costs.items()))
        full = interpolated_total(costs, range(args.current, args.current + args.steps))
        check = interpolated_total(costs, range(args.current, args.current + args.full_steps))
        print(f"full recompute  {args.steps:3d} steps: ~ {full:.2f} s estimated (interpolated from the probes; "
              f"the same interpolation gives {check:.2f} s for the {args.full_steps} steps measured above)")
    again = timed_rollout(model, batch, args, args.steps, full=False)[0]
    print(f"cached          {args.steps:3d} steps: {again:8.2f} s measured again "
          f"({1e3 * again / args.steps:.0f} ms/step)")
    how = "measured" if args.full_steps >= args.steps else "full recompute estimated"
    print(f"speed-up cached vs full recompute: {full / max(cached, again):.1f}x with the slower cached run, "
          f"{full / min(cached, again):.1f}x with the faster ({how})")
    write_record("rollout_cache", {"cached (s)": max(cached, again), f"full recompute (s, {how})": full,
                                   "speed-up": full / max(cached, again)})

if __name__ == "__main__":
    main()
