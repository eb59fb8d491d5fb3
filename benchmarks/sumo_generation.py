"""End-to-end SUMO scene generation speed (simulate + convert + write), 1 vs 2 worker processes.

Prints scenes/s for each and the ratios: 2 workers vs 1, and 2 workers vs the 5 scenes/s goal.
Run: `python benchmarks/sumo_generation.py` (about a minute).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from _record import write_record
from hydra import compose, initialize_config_dir

from arma.data.sumo.prepare import check_config, prepare_split

CONF = Path(__file__).resolve().parents[1] / "conf"
GOAL_SCENES_PER_S = 5.0


def measure(num_workers: int, out: Path) -> tuple[int, float]:
    overrides = ["data=sumo", f"num_workers={num_workers}", f"paths.data_dir={out}",
                 "data.splits.val.networks=2", "data.sim.duration=240"]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("prepare", overrides=overrides)
    check_config(cfg)
    t0 = time.perf_counter()
    summary = prepare_split(cfg, "val", out / "val")
    return summary["scenes"], time.perf_counter() - t0


def main() -> None:
    rates = {}
    for workers in (1, 2):
        out = Path(tempfile.mkdtemp(prefix="arma-bench-"))
        try:
            scenes, seconds = measure(workers, out)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        rates[workers] = scenes / seconds
        print(f"{workers} worker(s): {scenes} scenes in {seconds:.1f} s = {rates[workers]:.1f} scenes/s")
    print(f"2 workers vs 1: {rates[2] / rates[1]:.2f}x")
    print(f"2 workers vs goal ({GOAL_SCENES_PER_S:.0f} scenes/s on 2 cores): {rates[2] / GOAL_SCENES_PER_S:.1f}x")
    write_record("sumo_generation", {"1 worker (scenes/s)": rates[1], "2 workers (scenes/s)": rates[2],
                                     "2 workers vs 1": rates[2] / rates[1]})


if __name__ == "__main__":
    main()
