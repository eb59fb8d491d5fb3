"""Networks of a trained stage from its checkpoint, without the training code (rollouts and evaluation use this)."""

from __future__ import annotations

import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from arma.models.config import LEGACY_DEFAULTS, ModelConfig, model_config
from arma.models.foundation import FoundationModel
from arma.models.meta_action import MetaActionInjector, MetaActionPredictor
from arma.models.regression import RegressionModel
from arma.utils.errors import UserError

# stage name -> (networks it holds, meta-action horizon)
STAGE_NETWORKS: dict[str, tuple[tuple[str, ...], str | None]] = {
    "foundation": (("foundation",), None),
    "meta": (("foundation", "predictor", "injector"), "frame"),
    "joint": (("foundation", "predictor", "injector"), "frame"),
    "long_interval": (("foundation", "predictor", "injector"), "interval"),
    "regression": (("regression",), "interval"),
}
_BUILDERS: dict[str, type[nn.Module]] = {"foundation": FoundationModel, "predictor": MetaActionPredictor,
                                         "injector": MetaActionInjector, "regression": RegressionModel}


RELEASE_KEY = "arma_release"  # a release checkpoint's record of the data it was trained on (training.release)


class CheckpointError(UserError):
    """A checkpoint that cannot be loaded as a trained stage; the message names the file and the key."""


@dataclass
class TrainedNetworks:
    """The eval-mode networks of one checkpoint and what they are."""

    path: Path
    stage: str  # foundation | meta | joint | long_interval | regression
    cfg: ModelConfig
    foundation: FoundationModel | None = None
    predictor: MetaActionPredictor | None = None
    injector: MetaActionInjector | None = None
    regression: RegressionModel | None = None
    init_checkpoint: str | None = None  # the foundation a staged run started from
    trained_on: dict[str, Any] | None = None  # a release checkpoint's data versions (preprocess.versions)

    @property
    def meta_horizon(self) -> str | None:
        """"frame" (frame-level meta-actions), "interval" (one per future interval) or None (no meta-actions)."""
        return STAGE_NETWORKS[self.stage][1]


def _split_state(state: dict[str, Tensor], prefix: str) -> dict[str, Tensor]:
    return {k[len(prefix) + 1:]: v for k, v in state.items() if k.startswith(prefix + ".")}


def resolve_checkpoint(path: Path) -> Path:
    """``path``, or ``path.ckpt`` for a name without the suffix (``ckpt=release/meta``); a missing file fails, and
    one in a folder of released models lists the names it holds."""
    if not path.is_file() and not path.suffix and path.with_suffix(".ckpt").is_file():
        return path.with_suffix(".ckpt")
    if path.is_file():
        return path
    names = sorted(p.stem for p in path.parent.glob("*.ckpt")) if path.parent.name == "release" else []
    known = f"; {path.parent} holds: {', '.join(names)}" if names else ""
    raise CheckpointError(f"ckpt={path}: no such checkpoint{known}")


def load_trained(path: str | Path, map_location: str | torch.device = "cpu") -> TrainedNetworks:
    """Rebuild the networks of a stage checkpoint (``<run>/checkpoints/*.ckpt``), load them strictly, in eval mode
    on ``map_location``."""
    path = resolve_checkpoint(Path(path))
    try:
        checkpoint: dict[str, Any] = torch.load(path, map_location=map_location, weights_only=False)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile) as err:
        raise CheckpointError(f"ckpt={path}: not a readable checkpoint (truncated or another kind of file: "
                              f"{type(err).__name__}: {err})") from None
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise CheckpointError(f"ckpt={path}: not a checkpoint of arma's train.py (no state_dict)")
    hparams = checkpoint.get("hyper_parameters", {})
    stage = hparams.get("name") or "foundation"
    if stage not in STAGE_NETWORKS:
        raise CheckpointError(f"{path}: hyper_parameters.name={stage!r} is not a known stage "
                              f"({sorted(STAGE_NETWORKS)})")
    if "model" not in hparams:
        raise CheckpointError(f"{path}: no hyper_parameters.model (not a checkpoint of arma's train.py)")
    cfg = model_config({**LEGACY_DEFAULTS, **hparams["model"]})
    state = checkpoint["state_dict"]
    nets = TrainedNetworks(path=path, stage=stage, cfg=cfg, init_checkpoint=(hparams.get("init") or {}).get("ckpt"),
                           trained_on=checkpoint.get(RELEASE_KEY))
    for name in STAGE_NETWORKS[stage][0]:
        module = _BUILDERS[name](cfg)
        try:
            module.load_state_dict(_split_state(state, name), strict=True)
        except RuntimeError as err:
            raise CheckpointError(f"{path}: the {name} weights do not fit model.* of its own config: {err}") from None
        setattr(nets, name, module.to(map_location).eval())
    return nets
