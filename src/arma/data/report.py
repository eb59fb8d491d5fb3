"""Markdown table of a prepared dataset from its split summaries.

``python -m arma.data.report data/sumo``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def dataset_table(dataset_dir: str | Path) -> str:
    """Scenes, shards, generation time and ego maneuver counts per split."""
    summaries = {p.parent.name: json.loads(p.read_text()) for p in sorted(Path(dataset_dir).glob("*/summary.json"))}
    if not summaries:
        raise FileNotFoundError(f"{dataset_dir}: no <split>/summary.json (run `python prepare.py` first)")
    maneuvers = sorted({m for s in summaries.values() for m in s.get("maneuvers", {})})
    head = ["split", "scenes", "shards", "agents/scene", "seconds", "scenes/s", "cache s", *maneuvers]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for split, s in summaries.items():
        cells = [split, s["scenes"], s["shards"], s.get("agents_per_scene", ""), s["seconds"],
                 s.get("scenes_per_second") or "reused", s.get("cache", {}).get("seconds", "-"),
                 *(s.get("maneuvers", {}).get(m, 0) for m in maneuvers)]
        rows.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dataset_dir")
    print(dataset_table(p.parse_args().dataset_dir))


if __name__ == "__main__":
    main()
