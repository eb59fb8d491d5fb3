"""An entry point run in this process (`pipeline.py in_process=true`, the tests' run_script) ends as its process
would and leaves the process as it found it, also nested in another Hydra app."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import sys
from pathlib import Path

import torch
from helpers import ROOT
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from arma.utils.inprocess import needs_process, run_entry_point


def _state() -> tuple:
    return (sys.argv[:], os.getcwd(), dict(os.environ), torch.get_num_threads(), logging.getLogger().handlers[:],
            GlobalHydra.instance().hydra)


def test_a_user_error_returns_its_status_and_puts_the_process_back(tmp_path: Path) -> None:
    before = _state()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = run_entry_point(ROOT / "tables.py", [f"root={tmp_path / 'missing'}", f"hydra.run.dir={tmp_path}"],
                               {**os.environ, "ARMA_PROBE": "1"})
    assert code == 2
    assert err.getvalue().strip().splitlines()[-1].startswith(f"error: root={tmp_path / 'missing'}: no such folder")
    assert _state() == before and "ARMA_PROBE" not in os.environ


def test_nested_in_a_hydra_app_it_keeps_the_outer_app_s_state(tmp_path: Path) -> None:
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        outer = GlobalHydra.instance().hydra
        with contextlib.redirect_stderr(io.StringIO()):
            code = run_entry_point(ROOT / "tables.py", [f"root={tmp_path}", "tables=[nope]",
                                                        f"hydra.run.dir={tmp_path}"])
        assert code == 2 and GlobalHydra.instance().hydra is outer
        assert compose("pipeline", overrides=["profile=tiny"]).profile.name == "tiny"  # the outer app still composes


def test_runs_that_start_processes_get_their_own() -> None:
    assert needs_process(["seed=1", "trainer=ddp_cpu"]) and needs_process(["hydra/launcher=submitit_slurm"])
    assert needs_process(["trainer.devices=2"]) and needs_process(["logger=wandb"])
    assert not needs_process(["trainer.max_steps=2", "logger=csv", "seed=1"])
