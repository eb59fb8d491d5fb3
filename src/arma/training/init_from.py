"""Initialise a stage from another run's checkpoint (distinct from resuming), and freeze submodules by name."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from arma.training.state_check import check_state_shapes
from arma.utils.errors import MissingInputError, UserError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class InitReport:
    """What an initialisation loaded: the checkpoint, the tensors it filled and the ones left new."""

    checkpoint: str
    loaded: list[str]
    new: list[str]


def check_hist_ma(ours: Mapping[str, Any], checkpoint: Mapping[str, Any], state: Mapping[str, Tensor],
                  source: str) -> None:
    """A checkpoint with a meta-action predictor must have been trained with the same ``model.hist_ma``."""
    has_predictor = any(k.startswith("predictor.") for k in state)
    theirs = checkpoint.get("hyper_parameters", {}).get("model", {}).get("hist_ma")
    mine = bool(ours.get("hist_ma", True))
    if has_predictor and theirs is not None and bool(theirs) != mine:
        raise UserError(f"model.hist_ma={str(mine).lower()}, but {source} was trained "
                        f"with model.hist_ma={str(bool(theirs)).lower()}: set model.hist_ma to match")


def initialise_from(module: nn.Module, path: str | Path, new_prefixes: Sequence[str],
                    model_cfg: Mapping[str, Any]) -> InitReport:
    """Load ``path``'s weights into ``module`` strictly, except tensors under ``new_prefixes`` may be absent.

    Unexpected tensors, shape mismatches and missing tensors outside ``new_prefixes`` fail listing the keys.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingInputError(f"stage.init.ckpt={path}: no such checkpoint")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
        state = checkpoint["state_dict"]
    except Exception as err:  # any unreadable file: name it
        raise UserError(f"stage.init.ckpt={path}: not a readable stage checkpoint ({type(err).__name__}: {err})") \
            from None
    check_hist_ma(model_cfg, checkpoint, state, str(path))
    expected = module.state_dict()
    new = sorted(k for k in expected if k not in state and k.startswith(tuple(new_prefixes)))
    check_state_shapes({k: v for k, v in expected.items() if k not in new}, state, f"stage.init.ckpt={path}")
    module.load_state_dict(state, strict=False)
    report = InitReport(checkpoint=str(path), loaded=sorted(state), new=new)
    log.info("initialised from %s: %d tensors loaded, %d new: %s", path, len(report.loaded), len(new),
             ", ".join(_group(new)) or "none")
    return report


def freeze_modules(module: nn.Module, names: Sequence[str]) -> list[nn.Module]:
    """Set ``requires_grad=False`` on the submodules ``names`` (e.g. ``foundation``); an unknown name fails."""
    frozen = []
    for name in names:
        try:
            sub = module.get_submodule(name)
        except AttributeError:
            known = sorted(n for n, _ in module.named_children())
            raise UserError(f"stage.freeze: {name!r} is not a submodule of this stage (known: {known})") from None
        sub.requires_grad_(False)
        frozen.append(sub)
    return frozen


def _group(keys: Sequence[str]) -> list[str]:
    """Tensor names shortened to their two outer modules (``predictor.history``) for a readable log line."""
    return sorted({".".join(k.split(".")[:2]) for k in keys})
