"""A benchmark's result as a JSON record, docs/results/<benchmark>-<machine kind>.json, rendered into the docs.

A record holds the figures, the machine (CPU model, the flags that decide its speed, cores, torch version), the
git commit and the date; it replaces the record of the same benchmark on the same machine kind.
``python scripts/render_results.py`` renders docs/results.md and the README's results table from the records.
"""

from __future__ import annotations

import datetime
import json
import re
import subprocess
from pathlib import Path
from typing import Any

from arma.utils.machine import machine

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def _commit() -> str:
    """The checkout's commit, with ``-dirty`` when tracked files differ from it; ``unknown`` outside git."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()

    try:
        head = git("rev-parse", "--short=12", "HEAD")
        return head + ("-dirty" if git("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_record(name: str, figures: dict[str, float | int | str], root: Path = RESULTS,
                 info: dict[str, Any] | None = None) -> Path:
    """Write ``figures`` of benchmark ``name`` as ``<root>/<name>-<machine kind>.json`` (replacing the previous
    record for that benchmark and kind); ``info`` is the machine (default: this one). Returns the path."""
    if not re.fullmatch(r"[a-z0-9_]+", name):
        raise ValueError(f"benchmark name {name!r}: lower-case letters, digits and underscores only")
    info = machine() if info is None else info
    record = {"benchmark": name, "figures": figures, "machine": info, "commit": _commit(),
              "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d")}
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"{name}-{info['kind']}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)
    print(f"record: {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}")
    return path
