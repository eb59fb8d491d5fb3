"""Token round-trip quality and action statistics of a prepared split, as JSON.

``python -m arma.kinematics.report data/sumo/val [--limit N] [--out report.json]``
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import torch

from arma.data import iter_scenes
from arma.kinematics.config import tokens_config
from arma.kinematics.quality import roundtrip_errors
from arma.kinematics.stats import action_statistics
from arma.kinematics.vocab import ActionVocab


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("split_dir")
    p.add_argument("--limit", type=int, default=None, help="first N scenes only")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    cfg = tokens_config(None)
    vocab = ActionVocab.from_config(cfg.vocab)
    scenes = list(itertools.islice(iter_scenes(args.split_dir), args.limit))
    report = {"split": str(args.split_dir), "scenes": len(scenes), "vocab_size": vocab.size,
              "roundtrip": roundtrip_errors(scenes, vocab, cfg), "actions": action_statistics(scenes)}
    text = json.dumps(report, indent=2)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)
    return report


if __name__ == "__main__":
    main()
