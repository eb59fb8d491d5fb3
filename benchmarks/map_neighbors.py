"""Forward + backward speed and peak memory of agent→map attention over all map tokens vs k nearest.

Default-size FoundationModel (D = 64, 3 fusion + 3 temporal layers) in train mode on one random batch of
2 scenes × 24 agents × 91 frames × 400 map tokens, ``model.map_neighbors`` 0 (all tokens) vs 32. Each
setting runs in its own subprocess so its peak resident memory (ru_maxrss) is its own; the ratio is measured
in this run. Run: `python benchmarks/map_neighbors.py [iterations] [neighbors] [threads]` (defaults 3, 32 and
torch's default thread count).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path

from _record import write_record

SCENES, AGENTS, FRAMES, POLYLINES = 2, 24, 91, 400


def worker(neighbors: int, iterations: int, threads: int) -> dict:
    import torch

    if threads > 0:
        torch.set_num_threads(threads)
    from arma.models import FoundationModel, ModelConfig
    from arma.models.random_batch import RandomSceneSizes, random_batch

    # the model the README's figures were measured with (ModelConfig's defaults before they became the YAML's)
    cfg = ModelConfig(map_neighbors=neighbors, map_points=20, dropout=0.1, agent_feature_frequencies=0)
    sizes = RandomSceneSizes(scenes=SCENES, agents=AGENTS, frames=FRAMES, polylines=POLYLINES,
                             points=cfg.map_points, attr_dim=cfg.map_attr_dim)
    batch = random_batch(sizes, seed=0)
    torch.manual_seed(0)
    model = FoundationModel(cfg).train()

    def step() -> None:
        model.zero_grad(set_to_none=True)
        logits = model(batch)
        logits[batch.agent_keys()].logsumexp(-1).mean().backward()

    step()  # warm-up
    start = time.perf_counter()
    for _ in range(iterations):
        step()
    seconds = (time.perf_counter() - start) / iterations
    return {"neighbors": neighbors, "seconds": seconds, "rate": SCENES * AGENTS * FRAMES / seconds,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "threads": torch.get_num_threads()}


def main() -> None:
    iterations = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    neighbors = int(sys.argv[2]) if len(sys.argv) > 2 else 32
    threads = int(sys.argv[3]) if len(sys.argv) > 3 else 0
    print(f"forward+backward, D=64, 3+3 layers, {SCENES} scenes × {AGENTS} agents × {FRAMES} frames × "
          f"{POLYLINES} map tokens, {iterations} timed iterations after 1 warm-up")
    results = {}
    for k in (0, neighbors):
        proc = subprocess.run([sys.executable, __file__, "--worker", str(k), str(iterations), str(threads)],
                              cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(proc.stderr[-4000:])
        results[k] = r = json.loads(proc.stdout.strip().splitlines()[-1])
        label = "all map tokens" if k == 0 else f"{k} nearest"
        print(f"map_neighbors={k:<3d} ({label:14s}): {r['seconds']:.2f} s/iter = {r['rate']:.0f} agent-frames/s, "
              f"peak RSS {r['peak_rss_mb']:.0f} MB ({r['threads']} threads)")
    full, near = results[0], results[neighbors]
    print(f"speed-up map_neighbors={neighbors} vs 0: {near['rate'] / full['rate']:.2f}x; "
          f"peak RSS {near['peak_rss_mb'] / full['peak_rss_mb']:.2f}x")
    write_record("map_neighbors", {"all map tokens (s/iter)": full["seconds"],
                                   f"{neighbors} nearest (s/iter)": near["seconds"],
                                   "speed-up": near["rate"] / full["rate"],
                                   "peak RSS ratio": near["peak_rss_mb"] / full["peak_rss_mb"]})


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        print(json.dumps(worker(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))))
    else:
        main()
