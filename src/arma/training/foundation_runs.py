"""Find the foundation checkpoint a staged run starts from: ``foundation_ckpt=`` or the newest finished match."""

from __future__ import annotations

import json
import logging
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from arma.models.config import LEGACY_DEFAULTS
from arma.utils.errors import MissingInputError

log = logging.getLogger(__name__)

# model.* keys that shape the foundation's weights: a run differing in one of them cannot be loaded
FOUNDATION_KEYS = ("d_model", "num_heads", "position_head_ratio", "num_env_layers", "num_time_layers", "d_a",
                   "map_points", "map_attr_dim", "map_subgraph_layers", "ffn_mult", "num_agent_types",
                   "num_map_types", "num_signal_states", "prev_token", "prev_token_lags",
                   "agent_feature_frequencies", "leader_features")
DROPPED_OVERRIDES = ("stage", "foundation_ckpt", "model.hist_ma", "stage.", "ckpt_path", "hydra.")


class MissingFoundationError(MissingInputError):
    """A staged run found no foundation checkpoint; the message holds the command that trains one."""


def run_checkpoint(run_dir: Path) -> Path | None:
    """The best checkpoint a finished run reports in its metrics.json, else its last.ckpt."""
    metrics = json.loads((run_dir / "metrics.json").read_text())
    best = metrics.get("best_checkpoint")
    if best and Path(best).is_file():
        return Path(best)
    last = run_dir / "checkpoints" / "last.ckpt"
    return last if last.is_file() else None


def _matches(run_dir: Path, data_name: str, model: Mapping[str, Any]) -> bool:
    """A finished foundation run on the same data with the same foundation shape."""
    config_path, metrics_path = run_dir / "config_resolved.yaml", run_dir / "metrics.json"
    if not (config_path.is_file() and metrics_path.is_file()):
        return False
    cfg = OmegaConf.load(config_path)
    if cfg.get("stage", {}).get("name") != "foundation" or cfg.get("data", {}).get("name") != data_name:
        return False
    if "fit" not in json.loads(metrics_path.read_text()):
        return False
    keys = [k for k in FOUNDATION_KEYS if k in model]
    return foundation_shape(cfg.get("model", {}), keys) == foundation_shape(model, keys)


def foundation_shape(model: Mapping[str, Any], keys: Sequence[str] = FOUNDATION_KEYS) -> dict[str, Any]:
    """The ``keys`` of a model config that shape the foundation's weights (a key the config predates: its legacy
    default); without the previous-token input its lags shape nothing and are left out."""
    shape = {k: model.get(k, LEGACY_DEFAULTS.get(k)) for k in keys}
    if not shape.get("prev_token", True):
        shape.pop("prev_token_lags", None)
    return shape


def newest_foundation_run(search_root: Path, data_name: str, model: Mapping[str, Any]) -> Path | None:
    """Checkpoint of the newest (by metrics.json time) finished foundation run under ``search_root``."""
    runs = [p.parent for p in search_root.rglob("metrics.json") if _matches(p.parent, data_name, model)]
    for run in sorted(runs, key=lambda r: (r / "metrics.json").stat().st_mtime, reverse=True):
        ckpt = run_checkpoint(run)
        if ckpt is not None:
            return ckpt
    return None


def foundation_command(overrides: Sequence[str]) -> str:
    """The user's command with ``stage=foundation`` in place of the stage and its meta-only overrides."""
    kept = [o for o in overrides if not o.lstrip("+~").startswith(DROPPED_OVERRIDES)]
    return shlex.join(["python", "train.py", "stage=foundation", *kept])


def resolve_foundation(explicit: str | None, search_root: Path, data_name: str, model: Mapping[str, Any],
                       overrides: Sequence[str], stage_name: str) -> Path:
    """``explicit`` if given (must exist), else the newest matching finished run; else fail with the command."""
    if explicit:
        path = Path(explicit)
        if not path.is_file():
            raise MissingFoundationError(f"foundation_ckpt={explicit}: no such checkpoint; train a foundation with "
                                         f"`{foundation_command(overrides)}` or pass the path of an existing one")
        return path
    found = newest_foundation_run(search_root, data_name, model)
    if found is None:
        raise MissingFoundationError(
            f"stage={stage_name} fine-tunes a foundation model, and none was found: no finished stage=foundation run "
            f"on data={data_name} with these model sizes under {search_root}. Train one first:\n\n  "
            f"{foundation_command(overrides)}\n\nthen rerun this command (it picks the newest such run), or pass "
            "foundation_ckpt=<run dir>/checkpoints/<checkpoint>.ckpt")
    log.info("stage=%s starts from the newest finished foundation run: %s", stage_name, found)
    return found
