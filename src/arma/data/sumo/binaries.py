"""Locate and run the SUMO binaries bundled by the ``eclipse-sumo`` wheel."""

from __future__ import annotations

import os
import subprocess
from functools import cache
from pathlib import Path


class SumoError(RuntimeError):
    """A SUMO tool exited with an error; the message carries SUMO's own output."""


@cache
def sumo_home() -> Path:
    import sumo

    return Path(sumo.SUMO_HOME)


def binary(name: str) -> Path:
    path = sumo_home() / "bin" / name
    if not path.is_file():
        raise SumoError(f"SUMO binary {name!r} not found under {path.parent} (is eclipse-sumo installed?)")
    return path


def run_sumo_tool(name: str, args: list[str], work_dir: Path) -> str:
    """Run a SUMO binary in ``work_dir``; raise :class:`SumoError` with its stderr on failure."""
    env = {**os.environ, "SUMO_HOME": str(sumo_home())}
    proc = subprocess.run([str(binary(name)), *args], cwd=work_dir, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        text = (proc.stderr or proc.stdout).strip()
        raise SumoError(f"{name} failed with exit code {proc.returncode} in {work_dir}:\n{text}")
    return proc.stderr
