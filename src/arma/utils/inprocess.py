"""Run an entry point (``train.py``, ``evaluate.py``, ...) in this process, as ``python <script> <args>`` would.

It saves the ~10 s of importing torch and Lightning that each new process pays (``pipeline.py in_process=true``,
the tests). What a run changes process-wide (argv, environment, working directory, logging, torch's flags, Hydra's
global state) is put back afterwards, so runs can follow each other, or nest in another Hydra app. A run that
starts processes of its own (DDP ranks, a launcher, wandb's service) needs a process of its own:
:func:`needs_process`.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import logging
import os
import sys
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

# Overrides that start processes: such a run gets a process of its own.
OWN_PROCESS = ("trainer=ddp", "trainer.devices=", "trainer.strategy=", "hydra/launcher=", "logger=wandb")
LIGHTNING_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric")


def needs_process(args: Sequence[str]) -> bool:
    """Whether ``args`` ask for DDP, a launcher or wandb (:data:`OWN_PROCESS`)."""
    return any(a.startswith(OWN_PROCESS) for a in args)


@functools.cache
def entry_point(script: Path) -> Callable[[], None]:
    """The script's ``main`` (a ``hydra.main`` app), loaded once; Hydra finds ``conf/`` beside the file as it does
    for ``python <script>`` (the task function counts as ``__main__``'s)."""
    spec = importlib.util.spec_from_file_location(f"arma_entry_{script.stem}", script)
    if spec is None or spec.loader is None:
        raise FileNotFoundError(f"{script}: not a Python entry point")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main.__wrapped__.__module__ = "__main__"
    return module.main


def run_entry_point(script: Path, args: Sequence[str], env: Mapping[str, str] | None = None) -> int:
    """``python <script> <args>`` in this process, in ``script``'s folder with environment ``env`` (default: this
    one); returns the exit status a process would have (a traceback on stderr and 1 for an exception)."""
    main = entry_point(script.resolve())
    with process_state([str(script), *args], dict(os.environ) if env is None else dict(env), script.parent):
        try:
            main()
        except SystemExit as stop:
            if isinstance(stop.code, str):
                sys.stderr.write(stop.code + "\n")
            return stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
        except Exception:  # noqa: BLE001 - reported as a failed process reports it: traceback, exit 1 (Ctrl-C stops)
            sys.stderr.write(traceback.format_exc())
            return 1
    return 0


@contextlib.contextmanager
def process_state(argv: list[str], env: dict[str, str], cwd: Path) -> Iterator[None]:
    """Run with ``argv``, ``env`` and ``cwd``; afterwards put back those, the logging handlers, torch's flags and
    Hydra's global state."""
    import torch
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    environ, old_argv, old_cwd = dict(os.environ), sys.argv, os.getcwd()
    root = logging.getLogger()
    root_state = root.handlers[:], root.level
    lightning = {name: (lg.handlers[:], lg.propagate, lg.level)
                 for name in LIGHTNING_LOGGERS for lg in [logging.getLogger(name)]}
    torch_state = (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled(),
                   torch.is_deterministic_algorithms_warn_only_enabled(), torch.get_float32_matmul_precision())
    hydra, hydra_cfg = GlobalHydra.instance().hydra, HydraConfig.instance().cfg  # an outer app's, if nested
    GlobalHydra.instance().clear()
    os.environ.clear()
    os.environ.update(env)
    sys.argv = argv
    os.chdir(cwd)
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
        GlobalHydra.instance().hydra = hydra
        HydraConfig.instance().cfg = hydra_cfg
        os.chdir(old_cwd)
        sys.argv = old_argv
        os.environ.clear()
        os.environ.update(environ)
