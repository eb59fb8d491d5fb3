"""Shared test helpers: run the project's entry points as a user would."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from arma.utils.env import without_ddp_env

ROOT = Path(__file__).resolve().parents[1]


def clean_env(**extra: str) -> dict[str, str]:
    """The current environment without DDP variables (a leftover one makes a child wait as a worker)."""
    return without_ddp_env(WANDB_MODE="offline", HYDRA_FULL_ERROR="1", **extra)


def run_script(script: str, *overrides: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run a top-level Hydra script (e.g. prepare.py) with overrides in a clean environment."""
    proc = subprocess.run([sys.executable, str(ROOT / script), *overrides], cwd=ROOT, env=clean_env(),
                          capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(overrides)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}")
    return proc


def random_injector(cfg: object, std: float = 1.0) -> MetaActionInjector:  # noqa: F821
    """A MetaActionInjector with random (not the zero-initialised) tables, so injections change the logits."""
    import torch

    from arma.models import MetaActionInjector

    injector = MetaActionInjector(cfg)
    with torch.no_grad():
        for table in injector.tables:
            table.weight[:-1].normal_(0.0, std)  # the last row is the 'no meta-action' padding, kept at zero
    return injector
