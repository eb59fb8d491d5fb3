"""A benchmark's result as a JSON record, docs/results/<benchmark>-<machine kind>.json, rendered into the docs.

A record holds the figures, the machine (CPU model, the flags that decide its speed, cores, torch version), the
git commit and the date; it replaces the record of the same benchmark on the same machine kind.
``python scripts/render_results.py`` renders docs/results.md and the README's results table from the records.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import subprocess
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
SPEED_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")  # in rising order: the last one present names the kind


def _cpuinfo() -> tuple[str, set[str]]:
    """The CPU model name and its flags, from /proc/cpuinfo (Linux); else the platform's processor name."""
    path = Path("/proc/cpuinfo")
    if not path.is_file():
        return platform.processor() or platform.machine(), set()
    text = path.read_text()
    model = re.search(r"^model name\s*:\s*(.+)$", text, re.MULTILINE)
    flags = re.search(r"^flags\s*:\s*(.+)$", text, re.MULTILINE)
    return (model.group(1).strip() if model else platform.machine()), set(flags.group(1).split() if flags else ())


def machine() -> dict[str, Any]:
    """What a figure was measured on: CPU model, speed flags, logical cores, torch version, and its kind."""
    import torch

    model, flags = _cpuinfo()
    present = [f for f in SPEED_FLAGS if f in flags]
    cores = os.cpu_count() or 1
    kind = f"{cores}cpu-{present[-1].replace('_', '') if present else platform.machine().lower()}"
    return {"kind": kind, "cpu": model, "flags": present, "cores": cores, "torch": torch.__version__}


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
