"""One run of an entry point (prepare.py, train.py, evaluate.py) in a fixed run directory, recognised by its config.

A run directory holds ``pipeline_job.json``: the script and the overrides that define the run. A directory whose
stamp matches and whose ``metrics.json`` says it finished is skipped; an interrupted one is resumed (train.py from
its ``last.ckpt``, evaluate.py from its per-scene results); a directory stamped with other overrides is refused.
A lock file beside the directory keeps two jobs of a parallel sweep (SLURM) from running the same run twice.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arma.utils.atomic import write_json_atomic
from arma.utils.cli import EXIT_USER_ERROR
from arma.utils.errors import UserError
from arma.utils.inprocess import needs_process, run_entry_point

log = logging.getLogger(__name__)

STAMP = "pipeline_job.json"


class RunConflictError(UserError, RuntimeError):
    """A run directory holds a run of other overrides."""


class ChildUserError(UserError, RuntimeError):
    """An entry point run by the chain ended on a user error (exit 2, its one-line message printed above)."""


def failed(message: str, returncode: int) -> RuntimeError:
    """The error of a child entry point that exited ``returncode``: the user's when it answered a user error."""
    return ChildUserError(message) if returncode == EXIT_USER_ERROR else RuntimeError(message)


@dataclass(frozen=True)
class Job:
    """``python <script> <overrides> hydra.run.dir=<run_dir>``; ``finished_key`` must be in its metrics.json."""

    script: str
    run_dir: Path
    overrides: tuple[str, ...]
    finished_key: str | None = None   # e.g. "fit" for train.py; None = any metrics.json

    @property
    def fingerprint(self) -> str:
        text = json.dumps({"script": self.script, "overrides": list(self.overrides)})
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def command(self, scripts: Path, resume: bool) -> list[str]:
        """The command line, with the script under ``scripts`` (the project's entry-point folder)."""
        extra = ["ckpt_path=last"] if resume else []
        return [sys.executable, str(scripts / self.script), *self.overrides, f"hydra.run.dir={self.run_dir}",
                *extra]


def read_stamp(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / STAMP
    return json.loads(path.read_text()) if path.is_file() else None


def is_finished(job: Job) -> bool:
    """The run directory holds this job's stamp and a metrics.json of a finished run."""
    stamp, metrics = read_stamp(job.run_dir), job.run_dir / "metrics.json"
    if stamp is None or stamp.get("fingerprint") != job.fingerprint or not metrics.is_file():
        return False
    return job.finished_key is None or job.finished_key in json.loads(metrics.read_text())


def check_stamp(job: Job) -> None:
    """Refuse a directory that holds a run of other overrides (the profile changed under a finished chain)."""
    stamp = read_stamp(job.run_dir)
    if stamp is not None and stamp.get("fingerprint") != job.fingerprint:
        old, new = stamp.get("overrides", []), list(job.overrides)
        differ = sorted(set(old) ^ set(new))
        raise RunConflictError(f"{job.run_dir} holds a run of other overrides (differing: {differ}); move it away "
                               "or use another profile.name for the new settings")


@contextmanager
def run_lock(run_dir: Path) -> Iterator[None]:
    """An exclusive lock on ``<parent>/.<name>.lock`` (waits for a job of another process holding it)."""
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(run_dir.parent / f".{run_dir.name}.lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def launch(command: list[str], scripts: Path, in_process: bool) -> int:
    """Run ``command`` (``[python, <script>, *args]``) in ``scripts``; its exit status. ``in_process``: the script's
    ``main`` in this process (:mod:`arma.utils.inprocess`), unless its arguments start processes of their own."""
    if in_process and not needs_process(command[2:]):
        return run_entry_point(Path(command[1]), command[2:])
    return subprocess.run(command, cwd=scripts).returncode


def ensure(job: Job, scripts: Path, dry_run: bool = False, in_process: bool = False) -> str:
    """Run ``job`` (in ``scripts``, the project root) unless it finished; returns ``skipped``, ``ran``, ``resumed``
    or ``planned`` (dry run). ``in_process``: see :func:`launch`."""
    with run_lock(job.run_dir):
        check_stamp(job)
        if is_finished(job):
            log.info("finished, skipped: %s", job.run_dir)
            return "skipped"
        resume = (job.run_dir / "checkpoints" / "last.ckpt").is_file() and job.script == "train.py"
        command = job.command(scripts, resume)
        if dry_run:
            log.info("would run: %s", " ".join(command))
            return "planned"
        job.run_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(job.run_dir / STAMP, {"script": job.script, "overrides": list(job.overrides),
                                                "fingerprint": job.fingerprint})
        log.info("%s: %s", "resuming" if resume else "running", " ".join(command))
        returncode = launch(command, scripts, in_process)
        if returncode != 0:
            raise failed(f"{job.script} failed (exit {returncode}) for {job.run_dir}: {' '.join(command)}",
                         returncode)
        if not is_finished(job):
            raise RuntimeError(f"{job.script} exited 0 but {job.run_dir}/metrics.json is missing or has no "
                               f"{job.finished_key!r} section")
        return "resumed" if resume else "ran"


def run_always(script: str, overrides: Sequence[str], scripts: Path, dry_run: bool = False,
               in_process: bool = False) -> None:
    """A job that is cheap when done and checks that itself (prepare.py skips complete shards)."""
    command = [sys.executable, str(scripts / script), *overrides]
    if dry_run:
        log.info("would run: %s", " ".join(command))
        return
    log.info("running: %s", " ".join(command))
    returncode = launch(command, scripts, in_process)
    if returncode != 0:
        raise failed(f"{script} failed (exit {returncode}): {' '.join(command)}", returncode)
