"""Shared test helpers: run the project's entry points as a user would."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
from pathlib import Path

from arma.utils.env import without_ddp_env
from arma.utils.inprocess import needs_process, run_entry_point

ROOT = Path(__file__).resolve().parents[1]


def clean_env(**extra: str) -> dict[str, str]:
    """The current environment without DDP variables (a leftover one makes a child wait as a worker)."""
    return without_ddp_env(WANDB_MODE="offline", HYDRA_FULL_ERROR="1", **extra)


def run_script(script: str, *overrides: str, check: bool = True, isolated: bool | None = None,
               full_error: bool = True, **env: str) -> subprocess.CompletedProcess[str]:
    """Run a top-level Hydra script (e.g. prepare.py) with overrides in a clean environment.

    In this process by default (the same ``main`` a subprocess runs, with the environment, working directory,
    logging and torch's process-wide settings put back afterwards; it saves the ~10 s of importing torch and
    Lightning per run), in a subprocess when ``isolated`` or when an override asks for DDP or a launcher.
    ``full_error=False``: without HYDRA_FULL_ERROR, as a user runs it; ``env``: variables added to the environment."""
    if isolated is None:
        isolated = needs_process(overrides)
    environ = clean_env(**env)
    if not full_error:
        environ.pop("HYDRA_FULL_ERROR")
    proc = (_run_process if isolated else _run_in_process)(script, overrides, environ)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(overrides)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}")
    return proc


def _run_process(script: str, overrides: tuple[str, ...], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(ROOT / script), *overrides], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def _run_in_process(script: str, overrides: tuple[str, ...],
                    env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run_entry_point(ROOT / script, overrides, env)
    return subprocess.CompletedProcess([script, *overrides], code, out.getvalue(), err.getvalue())


def random_injector(cfg: object, std: float = 1.0) -> MetaActionInjector:  # noqa: F821
    """A MetaActionInjector with random (not the zero-initialised) tables, so injections change the logits."""
    import torch

    from arma.models import MetaActionInjector

    injector = MetaActionInjector(cfg)
    with torch.no_grad():
        for table in injector.tables:
            table.weight[:-1].normal_(0.0, std)  # the last row is the 'no meta-action' padding, kept at zero
    return injector
