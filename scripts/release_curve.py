"""Learning curves of release runs: each metric against optimizer steps and core-hours, with a gate line and a
log-linear extrapolation to the run's last step, the evidence a release card gives for a gate not (yet) met.

    python scripts/release_curve.py docs/images/foundation_curve.png release/resume/foundation-metrics.csv \
        --metric val/token_acc --gate val/token_acc=0.55 --metric val/loss --until 8000 [--cores 2]

Each CSV is a run's merged learning curve (``scripts/snapshot_release_run.py``); several CSVs are drawn as
separate lines (their file names label them). Core-hours are the run's ``time/elapsed_s`` × ``--cores``. The
extrapolation fits ``a + b·ln(step)`` to the last ``--fit-points`` validations and prints its value at ``--until``.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from arma.viz.render import save_figure  # noqa: E402

ELAPSED = "time/elapsed_s"


def read_curve(path: Path, metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, values, elapsed seconds; NaN where not logged) of the rows of ``path`` that log ``metric``."""
    rows = [r for r in csv.DictReader(path.open()) if r.get(metric) not in (None, "")]
    if not rows:
        raise SystemExit(f"error: {path}: no row logs {metric!r}")
    steps = np.array([int(r["step"]) for r in rows])
    values = np.array([float(r[metric]) for r in rows])
    elapsed = np.array([float(r[ELAPSED]) if r.get(ELAPSED) not in (None, "") else math.nan for r in rows])
    return steps, values, elapsed


def log_fit(steps: np.ndarray, values: np.ndarray, points: int) -> tuple[float, float] | None:
    """(a, b) of ``a + b·ln(step)`` fitted to the last ``points`` entries past step 0 (where ln is not defined: a
    staged run's step 0 is its foundation), or None with fewer than 3."""
    steps, values = steps[-points:], values[-points:]
    steps, values = steps[steps > 0], values[steps > 0]
    if len(steps) < 3:
        return None
    x, y = np.log(steps.astype(float)), values
    b, a = np.polyfit(x, y, 1)
    return float(a), float(b)


def draw(out: Path, csvs: list[Path], metrics: list[str], gates: dict[str, float], until: int | None,
         cores: int, fit_points: int) -> list[str]:
    """One panel per metric; returns the printed summary lines."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), dpi=110, squeeze=False)
    lines = []
    for ax, metric in zip(axes[0], metrics, strict=True):
        for path in csvs:
            steps, values, elapsed = read_curve(path, metric)
            label = path.stem.removesuffix("-metrics")
            ax.plot(steps, values, "o-", ms=3, label=label)
            fit = log_fit(steps, values, fit_points)
            hours = elapsed[-1] * cores / 3600 if not math.isnan(elapsed[-1]) else math.nan
            lines.append(f"{label} {metric}: {values[-1]:.4f} at step {steps[-1]} ({hours:.2f} core-hours)")
            if fit is not None and until and until > steps[-1]:
                grid = np.linspace(steps[-1], until, 50)
                ax.plot(grid, fit[0] + fit[1] * np.log(grid), "--", color=ax.lines[-1].get_color(),
                        label=f"{label}: a + b·ln(step) extrapolated")
                lines.append(f"  extrapolated to step {until}: {fit[0] + fit[1] * math.log(until):.4f} "
                             f"(fit over the last {min(fit_points, len(steps))} validations)")
        if metric in gates:
            ax.axhline(gates[metric], color="k", lw=0.8, ls=":", label=f"gate {gates[metric]:g}")
        ax.set_xlabel("optimizer step")
        ax.set_title(metric)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        _core_hours_axis(ax, csvs[0], metric, cores)
    fig.tight_layout()
    save_figure(fig, out)
    return lines


def _core_hours_axis(ax: plt.Axes, path: Path, metric: str, cores: int) -> None:
    """A top axis in core-hours, from the first run's (step, elapsed) pairs (linear between them)."""
    steps, _, elapsed = read_curve(path, metric)
    known = ~np.isnan(elapsed)
    if known.sum() < 2:
        return
    s = np.concatenate(([0.0], steps[known].astype(float)))  # the run starts at step 0, hour 0
    h = np.concatenate(([0.0], elapsed[known] * cores / 3600))
    top = ax.secondary_xaxis("top", functions=(lambda x: np.interp(x, s, h), lambda y: np.interp(y, h, s)))
    top.set_xlabel(f"core-hours ({path.stem.removesuffix('-metrics')}, {cores} cores)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("csvs", type=Path, nargs="+")
    parser.add_argument("--metric", action="append", required=True)
    parser.add_argument("--gate", action="append", default=[], help="METRIC=VALUE")
    parser.add_argument("--until", type=int, default=None, help="the run's last step (extrapolate to it)")
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--fit-points", type=int, default=5)
    args = parser.parse_args()
    gates = {k: float(v) for k, v in (g.split("=", 1) for g in args.gate)}
    for line in draw(args.out, args.csvs, args.metric, gates, args.until, args.cores, args.fit_points):
        print(line)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
