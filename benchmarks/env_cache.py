"""Seconds per training epoch of `stage=meta` with the T_env cache (`stage.env_cache=true`) vs without, same data.

Trains a one-batch foundation for the staged runs to start from, builds the cache once (a first cached run, not
timed), then runs one epoch of each alternately, ``repeats`` times, and prints the fastest `train/epoch_seconds`
of each and their ratio measured in this run.
Run: `python benchmarks/env_cache.py [override ...] [repeats]` (default `data=sumo_tiny loader.batch_size=2`)
after `python prepare.py data=...`.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from _record import write_record
from meta_vs_joint import train


def main() -> None:
    overrides = [a for a in sys.argv[1:] if "=" in a] or ["data=sumo_tiny", "loader.batch_size=2"]
    repeats = int(next((a for a in sys.argv[1:] if a.isdigit()), "2"))
    with tempfile.TemporaryDirectory(prefix="arma-env-bench-") as tmp:
        tmp_path = Path(tmp)
        train([*overrides, "trainer.limit_train_batches=1"], tmp_path / "foundation")
        staged = [*overrides, "stage=meta", f"foundation_ckpt={tmp_path / 'foundation' / 'checkpoints' / 'last.ckpt'}"]
        train([*staged, "stage.env_cache=true"], tmp_path / "build")
        best: dict[str, float] = {}
        for r in range(repeats):
            for cached in (False, True):
                fit = train([*staged, f"stage.env_cache={str(cached).lower()}"], tmp_path / f"{cached}{r}")["fit"]
                key = "cached" if cached else "computed"
                best[key] = min(best.get(key, float("inf")), fit["train/epoch_seconds"])
    ratio = best["computed"] / best["cached"]
    print(f"stage=meta, T_env computed: {best['computed']:.2f} s per epoch; read from the cache: "
          f"{best['cached']:.2f} s; {ratio:.2f}x (best of {repeats})")
    write_record("env_cache", {"overrides": " ".join(overrides), "computed (s/epoch)": best["computed"],
                               "cached (s/epoch)": best["cached"], "speed-up": ratio})


if __name__ == "__main__":
    main()
