"""Shared test helpers: run the project's entry points as a user would."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_DDP_VARS = ("LOCAL_RANK", "RANK", "WORLD_SIZE", "NODE_RANK", "MASTER_ADDR", "MASTER_PORT", "GROUP_RANK",
             "LOCAL_WORLD_SIZE")


def clean_env(**extra: str) -> dict[str, str]:
    """The current environment without DDP variables (a leftover one makes a child wait as a worker)."""
    env = {k: v for k, v in os.environ.items() if k not in _DDP_VARS}
    env.update({"WANDB_MODE": "offline", "HYDRA_FULL_ERROR": "1", **extra})
    return env


def run_script(script: str, *overrides: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run a top-level Hydra script (e.g. prepare.py) with overrides in a clean environment."""
    proc = subprocess.run([sys.executable, str(ROOT / script), *overrides], cwd=ROOT, env=clean_env(),
                          capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(overrides)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}")
    return proc
