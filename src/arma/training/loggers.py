"""Loggers of the runs: Lightning's WandbLogger with its run finished by the process that started it, and its
CSVLogger keeping the rows of a resumed run's earlier sessions."""

from __future__ import annotations

import csv
import multiprocessing.util
import os
import signal
import threading
import warnings
from types import FrameType
from typing import Any

from lightning.pytorch import loggers
from lightning.pytorch.loggers.logger import rank_zero_experiment


class WandbLogger(loggers.WandbLogger):
    """Lightning's ``WandbLogger`` whose run is finished by the process that started it.

    Under ``ddp_fork`` the loggers are built in the Hydra job's process and rank 0 starts the wandb run in a forked
    worker, which exits through ``os._exit`` at the end of the Trainer call: wandb's atexit hook never runs, the
    run is never finished and its offline file keeps only its header. Here a run started in a worker is finished
    when the Trainer call ends (:meth:`finalize`) or, should the worker end early (an exception, or the launcher's
    SIGTERM once another rank failed), when it exits (multiprocessing's exit finalizers), marked failed. A run
    started in the logger's own process stays open across fit and test: the job finishes it (``wandb.finish()``),
    or :meth:`finalize` does on a failure. (Under ``ddp_spawn`` Lightning starts the run in that process and the
    workers attach to it; they leave it alone.)
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._owner_pid = os.getpid()
        self._worker_run = False  # this worker process started the run (and must finish it)
        self._exit_hook: multiprocessing.util.Finalize | None = None

    @property
    def in_worker(self) -> bool:
        """Whether this process is a copy of the one that built the logger (a DDP worker)."""
        return os.getpid() != self._owner_pid

    @property
    def experiment(self) -> Any:
        """The wandb run (rank zero; a dummy elsewhere), started or attached to on first use."""
        starting = self._experiment is None and getattr(self, "_attach_id", None) is None
        run = super().experiment
        if starting and self._experiment is not None and self.in_worker:
            self._watch_worker_run()
        return run

    def _watch_worker_run(self) -> None:
        """Make sure a run this worker started gets finished: at the worker's exit (also after an exception), and
        on a SIGTERM nothing else handles (torch's launcher terminates the ranks still alive once one fails)."""
        self._worker_run = True
        self._exit_hook = multiprocessing.util.Finalize(None, self._finish, args=(1,), exitpriority=100)
        if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, self._on_sigterm)

    def _on_sigterm(self, signum: int, frame: FrameType | None) -> None:
        """Exit through ``SystemExit``, so the exit finalizer finishes the run; a no-op where Lightning's own
        handler (which chains this one during a Trainer call) is in charge."""
        if signal.getsignal(signal.SIGTERM) == self._on_sigterm:
            raise SystemExit(128 + signum)

    def finalize(self, status: str) -> None:
        """End of a Trainer call: also finish the run where a worker started it, or where the call failed."""
        super().finalize(status)
        if self._worker_run or (status != "success" and not self.in_worker):
            self._finish(0 if status == "success" else 1)

    def _finish(self, exit_code: int) -> None:
        """Finish the run; in a worker with SIGTERM ignored meanwhile (torch's launcher gives a terminated rank
        30 s before SIGKILL)."""
        if self._exit_hook is not None:
            self._exit_hook.cancel()
            self._exit_hook = None
        if self._experiment is None:
            return
        guard = self._worker_run and threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, signal.SIG_IGN) if guard else None
        try:
            self._experiment.finish(exit_code=exit_code)
            self._experiment = None
            self._worker_run = False
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, signal.SIG_DFL if previous == self._on_sigterm else previous)


class CSVLogger(loggers.CSVLogger):
    """Lightning's ``CSVLogger`` that keeps a resumed run's earlier rows.

    Lightning's writer deletes an existing ``metrics.csv`` when it starts, so a run resumed in its own folder
    would keep only the rows logged since. After :meth:`keep_until` (train.py calls it with the step of the
    checkpoint it resumes from) the rows up to that step stay in the file; the rows logged after it, before the
    interruption, are dropped: the resumed run logs those steps again. The row of the checkpoint's own batch,
    carried in the checkpoint (:class:`arma.training.callbacks.StepLogRow`), is added where the file lacks it.
    """

    _keep_until: int | None = None
    _checkpoint_row: dict[str, Any] | None = None

    def keep_until(self, step: int, checkpoint_row: dict[str, Any] | None = None) -> None:
        self._keep_until = step
        self._checkpoint_row = checkpoint_row

    @property
    @rank_zero_experiment
    def experiment(self) -> Any:
        if self._experiment is not None:
            return self._experiment
        if self._keep_until is None:
            return super().experiment
        earlier = earlier_rows(os.path.join(self.log_dir, "metrics.csv"), self._keep_until)
        if self._checkpoint_row is not None and not _holds(earlier, self._checkpoint_row):
            earlier.append(dict(self._checkpoint_row))
        with warnings.catch_warnings():  # "previous log files ... will be deleted": not the ones kept here
            warnings.filterwarnings("ignore", message="Experiment logs directory")
            writer = super().experiment  # deletes metrics.csv
        if earlier:
            writer.metrics.extend(earlier)
            writer.save()
        return writer


def _holds(rows: list[dict[str, Any]], row: dict[str, Any]) -> bool:
    """Whether one of ``rows`` is ``row`` as written: the same step, with all of its keys."""
    step = int(row["step"])
    return any(int(float(r["step"])) == step and row.keys() <= r.keys() for r in rows)


def earlier_rows(path: str, until: int) -> list[dict[str, str]]:
    """The rows of a metrics CSV with ``step <= until``, each with its non-empty fields (as written)."""
    if not os.path.isfile(path):
        return []
    with open(path, newline="") as f:
        rows = [{k: v for k, v in row.items() if v not in (None, "")} for row in csv.DictReader(f)]
    return [r for r in rows if "step" in r and int(float(r["step"])) <= until]
