"""Turn a finished train.py run into a release model: ``release/<name>.ckpt`` (weights only) and its model card
``release/<name>.json`` (arma.training.release).

    python scripts/make_release.py outputs/release/foundation foundation \
        --reproduce "python train.py experiment=release_foundation" \
        [--benchmarks decision=EVAL_RUN/metrics.json log=LOG_RUN/metrics.json ...] \
        [--notes-from release/resume/foundation.json] \
        [--curves release/curves/foundation-metrics.csv docs/images/foundation_curve.png ...]

Each benchmark row is an evaluate.py run's metrics.json, named by ``NAME=`` or else by its run folder; its
eval_identity.json beside it goes on the card with it. The release gates read the rows ``decision`` (the model on
the v2 decision list) and ``log`` (``ckpt=log`` on the same scenes) (arma.training.release_gates).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

from arma.training.release import release_run

ROOT = Path(__file__).resolve().parents[1]


def benchmark_row(spec: str) -> tuple[str, dict[str, Any]]:
    """``[NAME=]PATH`` -> (name, {"metrics": ..., "eval": the identity beside it or None})."""
    name, sep, rest = spec.partition("=")
    if not (sep and re.fullmatch(r"[\w.-]+", name)) or Path(spec).is_file():  # a Hydra run folder may hold '='
        name, rest = "", spec
    path = Path(rest)
    if not path.is_file():
        raise SystemExit(f"error: --benchmarks {spec}: no file {path}")
    identity = path.parent / "eval_identity.json"
    return name or path.parent.name, {"metrics": json.loads(path.read_text()),
                                      "eval": json.loads(identity.read_text()) if identity.is_file() else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="a finished train.py run directory")
    parser.add_argument("name", help="the release name (release/<name>.ckpt)")
    parser.add_argument("--reproduce", required=True, help="the one command that trains it from nothing")
    parser.add_argument("--benchmarks", nargs="*", default=[],
                        help="[NAME=]<eval run>/metrics.json: evaluations whose figures go on the card")
    parser.add_argument("--notes-from", type=Path, default=None,
                        help="the run's release/resume/<name>.json: its notes on the run's history go on the card")
    parser.add_argument("--curves", nargs="*", type=Path, default=[],
                        help="files of the run's learning curves (release/curves/, docs/images/): named on the card")
    parser.add_argument("--out", type=Path, default=ROOT / "release")
    args = parser.parse_args()
    rows = dict(benchmark_row(spec) for spec in args.benchmarks)
    notes = json.loads(args.notes_from.read_text()).get("notes", []) if args.notes_from else []
    missing = [str(p) for p in args.curves if not p.is_file()]
    if missing:
        raise SystemExit(f"error: --curves: no file {missing[0]}")
    curves = [str(p.resolve().relative_to(ROOT)) if p.resolve().is_relative_to(ROOT) else str(p) for p in args.curves]
    ckpt, card = release_run(args.run_dir, args.name, args.out, args.reproduce, rows, notes, curves)
    print(f"{ckpt} ({ckpt.stat().st_size / 1e6:.1f} MB), {card}")


if __name__ == "__main__":
    main()
