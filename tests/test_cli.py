"""User errors end an entry point with one line, ``error: <message>``, and exit status 2; bugs keep their traceback."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from helpers import run_script
from hydra.utils import instantiate

from arma.config import ConfigError
from arma.experiments.runs import ChildUserError, RunConflictError, run_always
from arma.models.checkpoint import CheckpointError
from arma.models.config import ModelConfigError
from arma.models.fast import SpeedConfigError
from arma.training.foundation_runs import MissingFoundationError
from arma.utils.cli import EXIT_USER_ERROR, user_errors
from arma.utils.errors import MissingInputError, UserError


def _run(script: str, *overrides: str, tmp_path: Path, isolated: bool = False) -> subprocess.CompletedProcess[str]:
    """``python <script>`` as a user runs it (no HYDRA_FULL_ERROR), writing under ``tmp_path``: the script's
    ``main`` in this process (exit status from its SystemExit), or in a subprocess when ``isolated``."""
    paths = [f"paths.{key}={tmp_path / key}" for key in ("data_dir", "log_dir", "output_dir")]
    return run_script(script, *overrides, *paths, f"hydra.run.dir={tmp_path / 'run'}", check=False,
                      isolated=isolated, full_error=False)


def _check_user_error(proc: subprocess.CompletedProcess[str], message: str) -> None:
    assert proc.returncode == EXIT_USER_ERROR, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert errors == [proc.stderr.strip().splitlines()[-1]], proc.stderr[-3000:]  # one line, the last
    assert errors[0].startswith(message), proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr + proc.stdout


@pytest.mark.slow
@pytest.mark.parametrize(("script", "overrides", "message"), [
    ("train.py", ["trainer.max_epochs=abc"], "error: trainer.max_epochs='abc': expected int | null"),
    ("train.py", ["stage=meta", "foundation_ckpt=missing.ckpt", "speed.compile=false"],
     "error: foundation_ckpt=missing.ckpt: no such checkpoint; train a foundation with `python train.py "
     "stage=foundation speed.compile=false"),
    ("tables.py", ["root=missing-runs"], "error: root=missing-runs: no such folder"),
    ("tables.py", ["root=conf", "tables=[nope]"], "error: tables: 'nope' is no table"),
    ("prepare.py", ["data.source=nope"], "error: data.source='nope': must be one of ['sumo', 'womd']"),
    ("evaluate.py", ["eval=decision", "eval.num_rollouts=0", "ckpt=missing.ckpt"],
     "error: eval.num_rollouts=0: must be >= 1"),
    ("evaluate.py", ["eval=decision", "ckpt=missing.ckpt"], "error: ckpt=missing.ckpt: no such checkpoint"),
    ("generate.py", ["ckpt=missing.ckpt", "scene=val/0", "inject=[{agent: ego, frame: 10, action: fly, frames: 40}]"],
     "error: inject[0].action='fly': unknown meta-action"),
    ("pipeline.py", ["evals=[nope]"], "error: evals: 'nope' is no evaluation"),
    ("pipeline.py", ["in_process=maybe"], "error: in_process='maybe': expected true or false"),
])
def test_user_error_is_one_line_and_exit_2(script: str, overrides: list[str], message: str, tmp_path: Path) -> None:
    _check_user_error(_run(script, *overrides, tmp_path=tmp_path), message)


@pytest.mark.slow
def test_a_process_ends_with_the_line_and_exit_status_2(tmp_path: Path) -> None:
    """The same in a real process: its exit status and the last line of its stderr."""
    proc = _run("train.py", "trainer.max_epochs=abc", tmp_path=tmp_path, isolated=True)
    _check_user_error(proc, "error: trainer.max_epochs='abc': expected int | null")


def test_user_error_exits_2_with_the_message(capsys: pytest.CaptureFixture[str],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit) as stop, user_errors():
        raise ConfigError("trainer.max_epochs='abc': expected int | null")
    assert stop.value.code == EXIT_USER_ERROR
    assert capsys.readouterr().err == "error: trainer.max_epochs='abc': expected int | null\n"


def test_bugs_and_full_error_keep_the_exception(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(KeyError), user_errors():
        raise KeyError("a bug")
    with pytest.raises(FileNotFoundError), user_errors():  # raised by the system (errno set): a bug, not the user's
        (tmp_path / "missing.txt").read_text()
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    with pytest.raises(ConfigError), user_errors():
        raise ConfigError("shown with its traceback")


def test_a_user_error_inside_an_instantiated_target_is_one_line(capsys: pytest.CaptureFixture[str],
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    target = {"_target_": "arma.training.schedules.warmup_cosine", "optimizer": None, "total_steps": 0}
    with pytest.raises(SystemExit) as stop, user_errors():
        instantiate(target)
    assert stop.value.code == EXIT_USER_ERROR
    assert capsys.readouterr().err.startswith("error: stage.scheduler.total_steps=0: must be a positive number")


@pytest.mark.parametrize("error", [ConfigError, ModelConfigError, SpeedConfigError, CheckpointError,
                                   MissingFoundationError, MissingInputError, RunConflictError, ChildUserError])
def test_every_user_error_type_is_one_type(error: type[Exception]) -> None:
    assert issubclass(error, UserError) and issubclass(error, ValueError)


def test_a_missing_input_is_still_a_file_not_found(capsys: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit), user_errors():
        raise MissingInputError("eval.list=x.json: no such benchmark list")
    assert capsys.readouterr().err == "error: eval.list=x.json: no such benchmark list\n"
    assert issubclass(MissingInputError, FileNotFoundError)


def test_a_child_entry_point_ending_on_a_user_error_is_the_users(tmp_path: Path) -> None:
    """The chain (pipeline.py) runs entry points in subprocesses: one that exits 2 has printed its one line, so the
    chain ends on a user error too; any other failure stays a bug."""
    for name, code in (("user.py", EXIT_USER_ERROR), ("bug.py", 1)):
        (tmp_path / name).write_text(f"raise SystemExit({code})\n")
    with pytest.raises(ChildUserError, match=r"user.py failed \(exit 2\)"):
        run_always("user.py", (), tmp_path)
    with pytest.raises(RuntimeError, match=r"bug.py failed \(exit 1\)") as bug:
        run_always("bug.py", (), tmp_path)
    assert not isinstance(bug.value, UserError)
