"""The evaluation runs under a folder, read from their artefacts alone: ``eval_identity.json``, ``metrics.json``
and the per-scene records of evaluate.py run directories, the ``config_resolved.yaml`` / ``metrics.json`` of the
train.py run each evaluated checkpoint came from, and wandb offline runs of evaluate.py where no run directory
holds the same evaluation."""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from arma.evaluation.results import IDENTITY_FILE, read_done
from arma.utils.wandb_offline import read_offline_run

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ModelKind:
    """What a table row is: the training stage and whether the model reads its meta-action history."""

    stage: str
    hist_ma: bool | None = None      # None = either (stages without a history input)


@dataclass
class EvalRun:
    """One finished evaluation: what it scored and with what, its summary and per-scene records."""

    path: Path
    task: str
    stage: str
    hist_ma: bool | None
    seed: int
    data: str
    metrics: dict[str, Any]
    scenes: list[dict[str, Any]] = field(default_factory=list)
    train_metrics: dict[str, Any] = field(default_factory=dict)
    source: str = "metrics.json"
    mtime: float = 0.0

    @property
    def cell(self) -> tuple[str, str, bool | None, str, int]:
        return self.task, self.stage, self.hist_ma, self.data, self.seed

    def is_kind(self, kind: ModelKind) -> bool:
        return self.stage == kind.stage and (kind.hist_ma is None or self.hist_ma == kind.hist_ma)


@dataclass
class Found:
    """The runs found, those ignored as duplicates of a newer one, and folders that could not be read."""

    runs: list[EvalRun] = field(default_factory=list)
    duplicates: list[tuple[EvalRun, EvalRun]] = field(default_factory=list)   # (ignored, kept)
    unreadable: list[tuple[Path, str]] = field(default_factory=list)


def _train_side(ckpt: str) -> tuple[bool | None, dict[str, Any]]:
    """``model.hist_ma`` and the metrics.json of the train.py run that wrote ``ckpt`` (``<run>/checkpoints/x``)."""
    run = Path(ckpt).parent.parent
    hist, metrics = None, {}
    if (run / "config_resolved.yaml").is_file():
        model = OmegaConf.load(run / "config_resolved.yaml").get("model", {})
        hist = None if model.get("hist_ma") is None else bool(model.get("hist_ma"))
    if (run / "metrics.json").is_file():
        metrics = json.loads((run / "metrics.json").read_text())
    return hist, metrics


def _replayed(identity: dict[str, Any]) -> bool:
    """Whether an evaluation scored a replay (``ckpt=log`` / ``momentum`` / ``constant_velocity``): its stage is
    the replay's name, and it has no training run."""
    return identity.get("ckpt") == identity.get("stage")


def read_run_dir(path: Path) -> EvalRun | None:
    """An evaluate.py run directory; None while it has no metrics.json (unfinished)."""
    identity = json.loads((path / IDENTITY_FILE).read_text())
    if not (path / "metrics.json").is_file():
        return None
    metrics = json.loads((path / "metrics.json").read_text())
    hist, train_metrics = _train_side(str(identity["ckpt"])) if not _replayed(identity) else (None, {})
    scenes, _ = read_done(path)
    return EvalRun(path, str(identity["eval.name"]), str(identity["stage"]), hist, int(identity["seed"]),
                   str(identity["data"]), metrics, scenes, train_metrics, "metrics.json",
                   (path / "metrics.json").stat().st_mtime)


def read_wandb_run(path: Path) -> EvalRun | None:
    """A wandb offline run of evaluate.py (its resolved config and ``eval/*`` summary); None for other runs."""
    run = read_offline_run(path)
    cfg = run.config.get("config") or {}
    if cfg.get("task_name") != "evaluate" or not run.summary:
        return None
    identity = cfg.get("eval_identity") or {}
    if not identity:
        return None
    metrics = {k.removeprefix("eval/"): v for k, v in run.summary.items() if k.startswith("eval/")}
    hist, train_metrics = _train_side(str(identity["ckpt"])) if not _replayed(identity) else (None, {})
    return EvalRun(path, str(identity["eval.name"]), str(identity["stage"]), hist, int(identity["seed"]),
                   str(identity["data"]), metrics, [], train_metrics, "wandb", path.stat().st_mtime)


def _candidates(root: Path) -> Iterable[tuple[Path, str]]:
    for p in sorted(root.rglob(IDENTITY_FILE)):
        yield p.parent, "dir"
    for p in sorted(root.rglob("offline-run-*/run-*.wandb")):
        yield p, "wandb"


def find_runs(root: Path) -> Found:
    """Every finished evaluation under ``root``; per (task, stage, hist_ma, data, seed) the newest run directory
    wins (a wandb run only where no run directory holds that evaluation), the others are listed as duplicates."""
    found, by_cell = Found(), {}
    for path, kind in _candidates(root):
        try:
            run = read_run_dir(path) if kind == "dir" else read_wandb_run(path)
        except (OSError, ValueError, KeyError) as err:
            found.unreadable.append((path, f"{type(err).__name__}: {err}"))
            continue
        if run is None:
            continue
        old = by_cell.get(run.cell)
        if old is None:
            by_cell[run.cell] = run
            continue
        rank = lambda r: (r.source == "metrics.json", r.mtime)  # noqa: E731
        keep, drop = (run, old) if rank(run) > rank(old) else (old, run)
        by_cell[run.cell] = keep
        found.duplicates.append((drop, keep))
    found.runs = sorted(by_cell.values(), key=lambda r: (r.task, r.stage, str(r.hist_ma), r.seed))
    for path, why in found.unreadable:
        log.warning("could not read %s: %s", path, why)
    return found
