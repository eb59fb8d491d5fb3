"""Read back and validate the sim-agents submissions under a folder against the Scenario TFRecords they simulate
(arma.data.womd.submission.check_submission, arma.data.womd.reader.read_scenarios).

    python scripts/check_submission.py outputs/paper/womd_rehearsal/eval/realism --raw /path/to/scenario/validation

Every ``submission/`` folder under the first argument (one per realism run with ``eval.export=true``) must hold
``arma.binproto-*`` shards and ``submission.tar.gz`` whose members are those shards; exit 1 naming the fault.
"""

from __future__ import annotations

import argparse
import sys
import tarfile
from pathlib import Path

from arma.data.scene import Scene
from arma.data.womd.reader import read_scenarios
from arma.data.womd.submission import check_submission


def raw_scenes(raw: Path) -> dict[str, Scene]:
    """Every scene of the TFRecord files directly under ``raw``, by scenario id."""
    files = sorted(p for p in raw.glob("*.tfrecord*") if p.is_file())
    if not files:
        raise ValueError(f"{raw}: no *.tfrecord* file")
    return {s.scenario_id: s for path in files for s in read_scenarios(path)}


def check_folder(folder: Path, scenes: dict[str, Scene]) -> int:
    """Validate one ``submission/`` folder; returns its number of scenarios."""
    shards = sorted(folder.glob("arma.binproto-*"))
    if not shards:
        raise ValueError(f"{folder}: no arma.binproto-* shard")
    with tarfile.open(folder / "submission.tar.gz") as tar:
        members = sorted(tar.getnames())
    if members != [p.name for p in shards]:
        raise ValueError(f"{folder}/submission.tar.gz holds {members}, not the shards {[p.name for p in shards]}")
    return check_submission(shards, scenes)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="folder searched for submission/ folders")
    parser.add_argument("--raw", type=Path, required=True, help="folder of the split's Scenario TFRecord files")
    args = parser.parse_args(argv)
    folders = sorted(p for p in args.root.rglob("submission") if p.is_dir())
    try:
        if not folders:
            raise ValueError(f"{args.root}: no submission/ folder (no realism run with eval.export=true)")
        scenes = raw_scenes(args.raw)
        for folder in folders:
            print(f"{folder}: {check_folder(folder, scenes)} scenarios, read back and valid")
    except (ValueError, OSError, tarfile.TarError) as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()
