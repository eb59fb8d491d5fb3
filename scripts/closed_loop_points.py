"""The closed-loop evaluations of a release run's checkpoints at a few steps, as one learning-curve CSV that
``scripts/release_curve.py`` draws against steps and core-hours.

    python scripts/closed_loop_points.py release/resume/closed_loop foundation release/resume/foundation-metrics.csv \
        release/resume/foundation-closed_loop.csv [--add STEP=EVAL_RUN ...]

``--add`` first records an evaluate.py run of the checkpoint at STEP as ``<dir>/<name>-step<N>.json`` (``step``,
its ``metrics.json``, its ``eval_identity.json`` and the map version of the data it ran on: today's). Then reads
every ``<dir>/<name>-step<N>.json`` and writes one row per step: ``step``, ``time/elapsed_s`` (the run's fit
seconds at that step, interpolated in its metrics CSV) and every numeric metric of the evaluation.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

import numpy as np

from arma.preprocess.versions import MAP_VERSIONS
from arma.utils.atomic import write_bytes_atomic, write_json_atomic

ELAPSED = "time/elapsed_s"


def add_point(folder: Path, name: str, step: int, eval_run: Path) -> Path:
    """Record the evaluation run ``eval_run`` of the checkpoint at ``step`` as ``<folder>/<name>-step<N>.json``."""
    identity = json.loads((eval_run / "eval_identity.json").read_text())
    record = {"step": step, "eval_run": str(eval_run), "eval_identity": identity,
              "map_version": MAP_VERSIONS.get(str(identity.get("data"))),
              "metrics": json.loads((eval_run / "metrics.json").read_text())}
    out = folder / f"{name}-step{step:05d}.json"
    write_json_atomic(out, record)
    return out


def read_points(folder: Path, name: str) -> list[tuple[int, dict[str, float]]]:
    """(step, numeric metrics) of each ``<name>-step<N>.json`` in ``folder``, by step."""
    points = []
    for path in folder.glob(f"{name}-step*.json"):
        if not re.fullmatch(rf"{re.escape(name)}-step\d+\.json", path.name):
            continue
        record = json.loads(path.read_text())
        if "step" not in record or "metrics" not in record:
            raise SystemExit(f"error: {path}: needs 'step' and 'metrics'")
        metrics = {k: float(v) for k, v in record["metrics"].items()
                   if isinstance(v, (int, float)) and not isinstance(v, bool)}
        points.append((int(record["step"]), metrics))
    if not points:
        raise SystemExit(f"error: {folder}: no {name}-step<N>.json")
    return sorted(points, key=lambda p: p[0])


def elapsed_at(metrics_csv: Path, steps: list[int]) -> list[float]:
    """The run's fit seconds at each step, linear between its logged (step, elapsed) rows (step 0 at 0 s)."""
    known = [(int(r["step"]), float(r[ELAPSED])) for r in csv.DictReader(metrics_csv.open())
             if r.get(ELAPSED) not in (None, "")]
    if not known:
        raise SystemExit(f"error: {metrics_csv}: no row logs {ELAPSED!r}")
    s, e = np.array([0] + [k[0] for k in known], float), np.array([0.0] + [k[1] for k in known])
    order = np.argsort(s, kind="stable")
    return [float(x) for x in np.interp(steps, s[order], e[order])]


def points_csv(folder: Path, name: str, metrics_csv: Path, out: Path) -> int:
    """Write the CSV; returns its row count."""
    points = read_points(folder, name)
    elapsed = elapsed_at(metrics_csv, [p[0] for p in points])
    columns = sorted({k for _, m in points for k in m})
    lines = [",".join(["step", ELAPSED, *columns])]
    for (step, metrics), seconds in zip(points, elapsed, strict=True):
        lines.append(",".join([str(step), f"{seconds:.1f}", *(repr(metrics[c]) if c in metrics else ""
                                                               for c in columns)]))
    write_bytes_atomic(out, ("\n".join(lines) + "\n").encode())
    return len(points)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("name")
    parser.add_argument("metrics_csv", type=Path, help="the run's merged learning curve (its time/elapsed_s)")
    parser.add_argument("out", type=Path)
    parser.add_argument("--add", action="append", default=[], help="STEP=EVAL_RUN: record an evaluation first")
    args = parser.parse_args()
    for spec in args.add:
        step, _, run = spec.partition("=")
        print(f"recorded {add_point(args.folder, args.name, int(step), Path(run))}")
    rows = points_csv(args.folder, args.name, args.metrics_csv, args.out)
    print(f"wrote {args.out}: {rows} steps")


if __name__ == "__main__":
    main()
