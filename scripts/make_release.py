"""Turn a finished train.py run into a release model: ``release/<name>.ckpt`` (weights only) and its model card
``release/<name>.json`` (arma.training.release).

    python scripts/make_release.py outputs/release/foundation foundation \
        --reproduce "python train.py experiment=release_foundation" [--benchmarks EVAL_RUN/metrics.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from arma.training.release import release_run

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="a finished train.py run directory")
    parser.add_argument("name", help="the release name (release/<name>.ckpt)")
    parser.add_argument("--reproduce", required=True, help="the one command that trains it from nothing")
    parser.add_argument("--benchmarks", type=Path, nargs="*", default=[],
                        help="evaluate.py metrics.json files whose figures go on the card, by their run folder name")
    parser.add_argument("--out", type=Path, default=ROOT / "release")
    args = parser.parse_args()
    rows = {path.parent.name: json.loads(path.read_text()) for path in args.benchmarks}
    ckpt, card = release_run(args.run_dir, args.name, args.out, args.reproduce, rows)
    print(f"{ckpt} ({ckpt.stat().st_size / 1e6:.1f} MB), {card}")


if __name__ == "__main__":
    main()
