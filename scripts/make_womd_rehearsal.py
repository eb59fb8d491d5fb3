"""The WOMD-format rehearsal dataset: SUMO scenes written as Scenario TFRecords laid out as WOMD's ``scenario/``
folder (arma.data.womd.rehearsal), for ``make paper PROFILE=womd_rehearsal``.

    python scripts/make_womd_rehearsal.py OUT_DIR [--sumo-data DIR]

Writes ``OUT_DIR/scenario/{training,validation,testing}/`` (pass it as ``data.raw_dir``). Without ``--sumo-data``
it first generates the small SUMO dataset ``data=sumo_demo`` (324 scenes, about a minute) into ``OUT_DIR/sumo``;
``--sumo-data`` takes a prepared SUMO dataset folder instead (``<data_dir>/<name>`` holding train/, val/, test/).
A finished OUT_DIR (its ``scenario/rehearsal.json`` is there) is left as it is. OUT_DIR must be outside the project.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from arma.data.womd.rehearsal import read_manifest, write_rehearsal

ROOT = Path(__file__).resolve().parents[1]
SUMO_DATA = "sumo_demo"


def sumo_source(out_dir: Path) -> Path:
    """Generate ``data=sumo_demo`` (no training cache) under ``out_dir/sumo``; returns the dataset folder."""
    data_dir = out_dir / "sumo"
    command = [sys.executable, str(ROOT / "prepare.py"), f"data={SUMO_DATA}", f"paths.data_dir={data_dir}",
               "preprocess.enabled=false", f"hydra.run.dir={data_dir / 'hydra'}"]
    subprocess.run(command, cwd=ROOT, check=True)
    return data_dir / SUMO_DATA


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", type=Path, help="folder outside the project (scenario/ is written in it)")
    parser.add_argument("--sumo-data", type=Path, default=None, help="a prepared SUMO dataset folder to convert")
    args = parser.parse_args(argv)
    out_dir = args.out_dir.resolve()
    if out_dir == ROOT or ROOT in out_dir.parents:
        parser.error(f"{args.out_dir}: inside the project ({ROOT}); the rehearsal data must live outside it")
    scenario = out_dir / "scenario"
    if read_manifest(scenario) is not None:
        print(f"rehearsal dataset already there: {scenario}")
        return
    manifest = write_rehearsal(args.sumo_data or sumo_source(out_dir), scenario)
    counts = {folder: sum(f["scenes"] for f in files) for folder, files in manifest["splits"].items()}
    print(f"rehearsal dataset: {scenario} ({counts}); pass data.raw_dir={scenario}")


if __name__ == "__main__":
    main()
