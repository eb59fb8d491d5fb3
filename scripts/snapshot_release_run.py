"""Commit-ready resume state of a release run still in progress: ``release/resume/<name>-last.ckpt`` (the run's
``checkpoints/last.ckpt``: weights, optimizer, loop state), its learning curve so far appended to
``release/resume/<name>-metrics.csv`` (rows by step, earlier sessions kept) and ``release/resume/<name>.json`` (the
step reached, the validation curve, the command that resumes it).

    python scripts/snapshot_release_run.py outputs/release/foundation foundation \
        --resume "python train.py experiment=release_foundation hydra.run.dir=outputs/release/foundation" \
        [--earlier-seconds S] [--note TEXT ...]

``--earlier-seconds``: fit seconds of sessions the checkpoint does not record (a run started before its
``ElapsedTime`` state existed), added to the checkpoint's. ``--note``: a line on the run's history (e.g. a change
of its data mid-run), kept with those of earlier snapshots and carried to the model card
(``make_release.py --notes-from``).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path

import torch

from arma.utils.atomic import write_bytes_atomic

ROOT = Path(__file__).resolve().parents[1]
CLOCK = "ElapsedTime"  # the callback state that carries the fit seconds across sessions


def merged_rows(old: Path, new: Path) -> list[dict[str, str]]:
    """The CSV rows of both files, one per (step, columns logged), the newer file's winning, by step."""
    rows: dict[tuple[str, str], dict[str, str]] = {}
    for path in (old, new):
        if path.is_file():
            for row in csv.DictReader(path.open()):
                filled = {k: v for k, v in row.items() if v not in ("", None)}
                key = (filled.get("step", ""), ",".join(sorted(filled)))
                rows[key] = filled
    return sorted(rows.values(), key=lambda r: int(r.get("step", 0)))


def _shown(path: Path) -> Path:
    """``path`` relative to the project root where it lies inside it."""
    return path.resolve().relative_to(ROOT) if path.resolve().is_relative_to(ROOT) else path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("name")
    parser.add_argument("--resume", required=True, help="the train.py command of the run (ckpt_path= is added)")
    parser.add_argument("--earlier-seconds", type=float, default=0.0)
    parser.add_argument("--note", action="append", default=[])
    parser.add_argument("--out", type=Path, default=ROOT / "release" / "resume")
    args = parser.parse_args()
    if "ckpt_path=" in args.resume:
        parser.error(f"--resume {args.resume!r}: give the run's command without ckpt_path= (the snapshot's is added)")
    status_path = args.out / f"{args.name}.json"
    notes = json.loads(status_path.read_text()).get("notes", []) if status_path.is_file() else []
    checkpoint = torch.load(args.run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    clock = checkpoint.setdefault("callbacks", {}).setdefault(CLOCK, {"elapsed_s": 0.0})
    clock["elapsed_s"] = float(clock.get("elapsed_s", 0.0)) + args.earlier_seconds
    buffer = io.BytesIO()
    torch.save(checkpoint, buffer)
    ckpt = args.out / f"{args.name}-last.ckpt"
    write_bytes_atomic(ckpt, buffer.getvalue())
    rows = merged_rows(args.out / f"{args.name}-metrics.csv", args.run_dir / "csv" / "metrics.csv")
    columns = sorted({k for r in rows for k in r}, key=lambda k: (k != "step", k))
    text = io.StringIO()
    writer = csv.DictWriter(text, columns)
    writer.writeheader()
    writer.writerows(rows)
    write_bytes_atomic(args.out / f"{args.name}-metrics.csv", text.getvalue().encode())
    curve = [{"step": int(r["step"]), "val/token_acc": float(r["val/token_acc"]), "val/loss": float(r["val/loss"])}
             for r in rows if "val/token_acc" in r]
    status = {"name": args.name, "step": int(checkpoint["global_step"]), "fit_seconds": clock["elapsed_s"],
              "val": curve, "resume": f"{args.resume} ckpt_path={_shown(ckpt)}",
              "notes": notes + [n for n in args.note if n not in notes]}
    write_bytes_atomic(status_path, (json.dumps(status, indent=1) + "\n").encode())
    print(json.dumps(status, indent=1))


if __name__ == "__main__":
    main()
