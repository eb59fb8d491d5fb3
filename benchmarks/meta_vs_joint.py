"""Seconds per training epoch of `stage=meta` (staged: frozen foundation) vs `stage=joint` on the same data.

Trains a one-batch foundation for the staged run to start from, then runs one epoch of each stage (validation
off) alternately, ``repeats`` times, and prints the fastest `train/epoch_seconds` of each and the joint / meta
ratio measured in this run (paper, Table 2: 0.9 h vs 0.4 h per epoch, 2.25x).
Run: `python benchmarks/meta_vs_joint.py [override ...] [repeats]` (default `data=sumo_tiny loader.batch_size=2`)
after `python prepare.py data=...`.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from _record import write_record

from arma.utils.env import without_ddp_env

ROOT = Path(__file__).resolve().parents[1]
QUIET = ["logger=csv", "~callbacks.rich_progress_bar", "callbacks.model_checkpoint.monitor=null",
         "trainer.limit_val_batches=0", "trainer.max_epochs=1"]


def train(overrides: list[str], out: Path) -> dict:
    """One `train.py` run; its metrics.json."""
    cmd = [sys.executable, str(ROOT / "train.py"), *overrides, *QUIET, f"hydra.run.dir={out}"]
    proc = subprocess.run(cmd, cwd=ROOT, env=without_ddp_env(), capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-4000:])
    return json.loads((out / "metrics.json").read_text())


def main() -> None:
    overrides = [a for a in sys.argv[1:] if "=" in a] or ["data=sumo_tiny", "loader.batch_size=2"]
    repeats = int(next((a for a in sys.argv[1:] if a.isdigit()), "2"))
    with tempfile.TemporaryDirectory(prefix="arma-meta-bench-") as tmp:
        tmp_path = Path(tmp)
        train([*overrides, "trainer.limit_train_batches=1"], tmp_path / "foundation")
        ckpt = tmp_path / "foundation" / "checkpoints" / "last.ckpt"
        best: dict[str, dict] = {}
        for r in range(repeats):
            for stage in ("joint", "meta"):
                extra = [f"foundation_ckpt={ckpt}"] if stage == "meta" else []
                fit = train([*overrides, f"stage={stage}", *extra], tmp_path / f"{stage}{r}")["fit"]
                if stage not in best or fit["train/epoch_seconds"] < best[stage]["train/epoch_seconds"]:
                    best[stage] = fit
    for stage, fit in best.items():
        print(f"stage={stage:5s}: {fit['train/epoch_seconds']:.2f} s per epoch, "
              f"{fit['train/agent_frames_per_s']:.0f} agent-frames/s ({fit['train/agent_frames']:.0f} agent-frames)")
    ratio = best["joint"]["train/epoch_seconds"] / best["meta"]["train/epoch_seconds"]
    print(f"joint / meta seconds per epoch: {ratio:.2f}x (paper: 0.9 h / 0.4 h = 2.25x); best of {repeats}")
    write_record("meta_vs_joint", {"overrides": " ".join(overrides),
                                   "meta (s/epoch)": best["meta"]["train/epoch_seconds"],
                                   "joint (s/epoch)": best["joint"]["train/epoch_seconds"], "joint / meta": ratio})


if __name__ == "__main__":
    main()
