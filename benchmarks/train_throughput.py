"""Training throughput (agent-frames/s) and peak memory, and DDP with 2 processes vs 1 on CPU.

Runs `train.py` (foundation stage, default model sizes, data=sumo_tiny unless given) for a fixed number of
batches without validation, once on one process and once with `trainer=ddp_cpu`, and prints agent-frames/s,
peak resident memory and the 2-vs-1 ratio measured in this run (goal >= 1.6x).
Run: `python benchmarks/train_throughput.py [override ...] [batches]` (e.g. `data=sumo loader.batch_size=2 2`)
after `python prepare.py data=...`.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from arma.utils.env import without_ddp_env

ROOT = Path(__file__).resolve().parents[1]


def run(trainer: str, overrides: list[str], batches: int, out: Path, threads: int | None = None) -> dict:
    env = without_ddp_env()
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    cmd = [sys.executable, "-c", "import resource, runpy, sys; sys.argv = sys.argv[1:]; "
           "exec(\"try:\\n runpy.run_path(sys.argv[0], run_name='__main__')\\nexcept SystemExit:\\n pass\"); "
           "print('PEAK_RSS_MB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "
           "resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)",
           str(ROOT / "train.py"), *overrides, f"trainer={trainer}", f"hydra.run.dir={out}", "trainer.max_epochs=1",
           f"trainer.limit_train_batches={batches}", "trainer.limit_val_batches=0", "logger=csv",
           "~callbacks.rich_progress_bar", "callbacks.model_checkpoint.monitor=null"]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-4000:])
    peak = re.search(r"PEAK_RSS_MB ([\d.]+) ([\d.]+)", proc.stdout)
    ranks = sorted(out.glob("metrics.rank*.json")) or [out / "metrics.json"]
    metrics = [json.loads(p.read_text()) for p in ranks]
    frames = sum(m["fit"]["train/agent_frames"] for m in metrics)
    seconds = max(m["train_seconds"] for m in metrics)
    return {"agent_frames": frames, "seconds": seconds, "rate": frames / seconds,
            "peak_rss_mb": max(float(peak.group(1)), float(peak.group(2))) if peak else float("nan")}


def main() -> None:
    overrides = [a for a in sys.argv[1:] if "=" in a] or ["data=sumo_tiny"]
    batches = int(next((a for a in sys.argv[1:] if a.isdigit()), "6"))
    results = {}
    for name, trainer, threads in (("1 process, all cores", "cpu", None), ("1 process, 1 thread", "cpu", 1),
                                   ("2 processes (DDP)", "ddp_cpu", None)):
        with tempfile.TemporaryDirectory(prefix="arma-train-bench-") as tmp:
            results[name] = r = run(trainer, overrides, batches, Path(tmp), threads)
        print(f"{name:22s}: {r['agent_frames']:.0f} agent-frames in {r['seconds']:.1f} s = "
              f"{r['rate']:.0f} agent-frames/s, peak RSS {r['peak_rss_mb']:.0f} MB")
    ddp = results["2 processes (DDP)"]["rate"]
    print(f"DDP 2 processes vs 1 process on all cores: {ddp / results['1 process, all cores']['rate']:.2f}x; "
          f"vs 1 process on 1 thread: {ddp / results['1 process, 1 thread']['rate']:.2f}x "
          f"(each process runs {batches} batches)")


if __name__ == "__main__":
    main()
