"""Shared test helpers: run the project's entry points as a user would."""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io
import logging
import os
import subprocess
import sys
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path

from arma.utils.env import without_ddp_env

ROOT = Path(__file__).resolve().parents[1]
# Overrides that start processes (DDP ranks, a launcher, wandb's service): such runs get a subprocess.
ISOLATED = ("trainer=ddp_cpu", "trainer.devices=", "trainer.strategy=", "hydra/launcher=", "logger=wandb")
LIGHTNING_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric")


def clean_env(**extra: str) -> dict[str, str]:
    """The current environment without DDP variables (a leftover one makes a child wait as a worker)."""
    return without_ddp_env(WANDB_MODE="offline", HYDRA_FULL_ERROR="1", **extra)


def run_script(script: str, *overrides: str, check: bool = True, isolated: bool | None = None,
               full_error: bool = True) -> subprocess.CompletedProcess[str]:
    """Run a top-level Hydra script (e.g. prepare.py) with overrides in a clean environment.

    In this process by default (the same ``main`` a subprocess runs, with the environment, working directory,
    logging and torch's process-wide settings put back afterwards; it saves the ~10 s of importing torch and
    Lightning per run), in a subprocess when ``isolated`` or when an override asks for DDP or a launcher.
    ``full_error=False``: without HYDRA_FULL_ERROR, as a user runs it."""
    if isolated is None:
        isolated = any(o.startswith(ISOLATED) for o in overrides)
    env = clean_env()
    if not full_error:
        env.pop("HYDRA_FULL_ERROR")
    proc = (_run_process if isolated else _run_in_process)(script, overrides, env)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(overrides)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}")
    return proc


def _run_process(script: str, overrides: tuple[str, ...], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(ROOT / script), *overrides], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


@functools.cache
def _entry_point(script: str) -> Callable[[], None]:
    """The script's ``main`` (a ``hydra.main`` app), loaded once; Hydra finds ``conf/`` beside the file as it does
    for ``python <script>`` (the task function counts as ``__main__``'s)."""
    spec = importlib.util.spec_from_file_location(f"arma_entry_{Path(script).stem}", ROOT / script)
    assert spec is not None and spec.loader is not None, script
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main.__wrapped__.__module__ = "__main__"
    return module.main


def _run_in_process(script: str, overrides: tuple[str, ...],
                    env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    main = _entry_point(script)
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with _process_state(script, overrides, env), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main()
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
            if isinstance(stop.code, str):
                err.write(stop.code + "\n")
        except BaseException:  # noqa: BLE001 - reported as a failed process reports it: traceback, exit 1
            err.write(traceback.format_exc())
            code = 1
    return subprocess.CompletedProcess([script, *overrides], code, out.getvalue(), err.getvalue())


@contextlib.contextmanager
def _process_state(script: str, overrides: tuple[str, ...], env: dict[str, str]) -> Iterator[None]:
    """What a run changes process-wide, saved and put back: argv, environment, cwd, logging, torch's flags."""
    import torch

    environ, argv, cwd = dict(os.environ), sys.argv, os.getcwd()
    root = logging.getLogger()
    root_state = root.handlers[:], root.level
    lightning = {name: (lg.handlers[:], lg.propagate, lg.level)
                 for name in LIGHTNING_LOGGERS for lg in [logging.getLogger(name)]}
    torch_state = (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled(),
                   torch.is_deterministic_algorithms_warn_only_enabled(), torch.get_float32_matmul_precision())
    os.environ.clear()
    os.environ.update(env)
    sys.argv = [str(ROOT / script), *overrides]
    os.chdir(ROOT)
    for name in LIGHTNING_LOGGERS:  # as in a fresh process, where Hydra's handlers come first: propagate to root
        logger = logging.getLogger(name)
        logger.handlers, logger.propagate = [], True
    try:
        yield
    finally:
        for handler in root.handlers:
            if handler not in root_state[0]:
                handler.close()
        root.handlers, root.level = root_state
        for name, (handlers, propagate, level) in lightning.items():
            logger = logging.getLogger(name)
            logger.handlers, logger.propagate, logger.level = handlers, propagate, level
        torch.set_num_threads(torch_state[0])
        torch.use_deterministic_algorithms(torch_state[1], warn_only=torch_state[2])
        torch.set_float32_matmul_precision(torch_state[3])
        os.chdir(cwd)
        sys.argv = argv
        os.environ.clear()
        os.environ.update(environ)


def random_injector(cfg: object, std: float = 1.0) -> MetaActionInjector:  # noqa: F821
    """A MetaActionInjector with random (not the zero-initialised) tables, so injections change the logits."""
    import torch

    from arma.models import MetaActionInjector

    injector = MetaActionInjector(cfg)
    with torch.no_grad():
        for table in injector.tables:
            table.weight[:-1].normal_(0.0, std)  # the last row is the 'no meta-action' padding, kept at zero
    return injector
