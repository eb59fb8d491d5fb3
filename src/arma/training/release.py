"""Release checkpoints: a finished train.py run as a weights-only checkpoint (``release/<name>.ckpt``, what
``load_trained`` and every entry point read) and its model card (``release/<name>.json``).

The checkpoint keeps ``state_dict`` and ``hyper_parameters`` (no optimizer, no loop state) plus, under
:data:`RELEASE_KEY`, the data it was trained on: the data name, the preprocessing cache key (which covers the
tokens / labels / preprocess config, the cache format and the labeler version), the labeler and cache format
versions, and a digest of the data config (the scenes). The card adds the run's steps, samples seen, fit seconds
over all sessions and the core-hours they are on this machine (every core busy), the machine, its val metrics,
the sha256 of the checkpoint, the command that reproduces it, its benchmark rows (each evaluation's metrics and
identity) and its quality gates judged on them (:mod:`arma.training.release_gates`).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from arma.models.checkpoint import RELEASE_KEY
from arma.preprocess.versions import data_versions
from arma.training.release_gates import gates_met, judge_gates
from arma.utils.atomic import write_bytes_atomic
from arma.utils.errors import UserError
from arma.utils.machine import machine

CARD_FORMAT = "arma-model-card"


def _val_metrics(metrics: dict[str, Any]) -> dict[str, float]:
    """The ``val/*`` figures of a run's metrics.json (its last validation)."""
    return {k: v for k, v in sorted((metrics.get("fit") or {}).items()) if k.startswith("val/")}


def _short_checkpoint_note(steps: int, run_steps: Any) -> list[str]:
    """A card note where last.ckpt stops short of the run's end (metrics.json's global_step), else none."""
    if run_steps is None or int(run_steps) == steps:
        return []
    return [f"The run ended at step {int(run_steps)}, its last.ckpt (these weights) at step {steps}: the val metrics "
            f"are the run's last validation, at step {int(run_steps)}, and the fit seconds those of the whole run."]


def release_run(run_dir: Path, name: str, out_dir: Path, reproduce: str,
                benchmarks: dict[str, Any] | None = None, notes: list[str] | None = None,
                curves: list[str] | None = None) -> tuple[Path, Path]:
    """Write ``<out_dir>/<name>.ckpt`` (weights only) and ``<name>.json`` (the model card) from the finished run
    ``run_dir`` (its ``checkpoints/last.ckpt``, ``config_resolved.yaml`` and ``metrics.json``); ``benchmarks``
    maps a row name to ``{"metrics": <metrics.json>, "eval": <eval_identity.json>}``; ``notes``: lines on the
    run's history (a data change mid-run, ...) for the card; ``curves``: the files of its learning curves."""
    ckpt_path, cfg_path, metrics_path = (run_dir / "checkpoints" / "last.ckpt", run_dir / "config_resolved.yaml",
                                         run_dir / "metrics.json")
    for path in (ckpt_path, cfg_path, metrics_path):
        if not path.is_file():
            raise UserError(f"{path}: missing; a release is made from a finished train.py run directory")
    cfg = OmegaConf.load(cfg_path)
    metrics = json.loads(metrics_path.read_text())
    checkpoint = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    versions = data_versions(cfg)
    weights = {"state_dict": checkpoint["state_dict"], "hyper_parameters": checkpoint["hyper_parameters"],
               RELEASE_KEY: {"name": name, **versions}}
    buffer = io.BytesIO()
    torch.save(weights, buffer)
    blob = buffer.getvalue()
    out_ckpt, out_card = out_dir / f"{name}.ckpt", out_dir / f"{name}.json"
    write_bytes_atomic(out_ckpt, blob)
    steps = int(checkpoint.get("global_step", metrics.get("global_step", 0)))  # the steps of the weights released
    notes = [*(notes or []), *_short_checkpoint_note(steps, metrics.get("global_step"))]
    world = int(metrics.get("world_size", 1))
    seconds = metrics.get("fit_seconds_all_sessions") or metrics.get("train_seconds")
    host = machine()
    core_hours = None if seconds is None else round(float(seconds) * host["cores"] / 3600, 3)
    val = _val_metrics(metrics)
    gates = judge_gates(name, val, benchmarks or {})
    card = {
        "format": CARD_FORMAT, "name": name, "stage": checkpoint["hyper_parameters"].get("name"),
        "model": checkpoint["hyper_parameters"].get("model"), "trained_on": versions,
        "steps": steps, "samples_seen": steps * int(cfg.loader.batch_size) * world,
        "fit_seconds": seconds, "cpu_hours": core_hours,
        "machine": host, "val": val, "benchmarks": benchmarks or {},
        "gates": gates, "gates_met": gates_met(gates),
        "sha256": hashlib.sha256(blob).hexdigest(), "bytes": len(blob), "reproduce": reproduce,
        "init_checkpoint": metrics.get("init_checkpoint"), "notes": notes, "curves": list(curves or []),
    }
    write_bytes_atomic(out_card, (json.dumps(card, indent=1, sort_keys=True) + "\n").encode())
    return out_ckpt, out_card
