"""User errors end an entry point with one line, ``error: <message>``, and exit status 2; bugs keep their traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ROOT, clean_env

from arma.config import ConfigError
from arma.utils.cli import EXIT_USER_ERROR, user_errors


def _run(script: str, *overrides: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    """``python <script>`` in a subprocess as a user runs it (no HYDRA_FULL_ERROR), writing under ``tmp_path``."""
    env = clean_env()
    env.pop("HYDRA_FULL_ERROR")
    paths = [f"paths.{key}={tmp_path / key}" for key in ("data_dir", "log_dir", "output_dir")]
    return subprocess.run([sys.executable, str(ROOT / script), *overrides, *paths, f"hydra.run.dir={tmp_path / 'run'}"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.slow
@pytest.mark.parametrize(("script", "overrides", "message"), [
    ("train.py", ["trainer.max_epochs=abc"], "error: trainer.max_epochs='abc': expected int | null"),
    ("train.py", ["stage=meta", "foundation_ckpt=missing.ckpt", "speed.compile=false"],
     "error: foundation_ckpt=missing.ckpt: no such checkpoint; train a foundation with `python train.py "
     "stage=foundation speed.compile=false"),
    ("tables.py", ["root=missing-runs"], "error: root=missing-runs: no such folder"),
])
def test_user_error_is_one_line_and_exit_2(script: str, overrides: list[str], message: str, tmp_path: Path) -> None:
    proc = _run(script, *overrides, tmp_path=tmp_path)
    assert proc.returncode == EXIT_USER_ERROR, proc.stderr[-3000:]
    assert proc.stderr.strip().splitlines()[-1].startswith(message), proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr + proc.stdout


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
