"""`python train.py`: compose the DataModule, the stage, loggers and callbacks from the config, then fit."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from arma.kinematics import ActionVocab, tokens_config
from arma.models.config import model_config
from arma.training.callbacks import read_metrics
from arma.training.datamodule import ArmaDataModule, split_caches

log = logging.getLogger(__name__)


def resolved_model_config(cfg: DictConfig) -> dict[str, Any]:
    """``cfg.model`` with ``d_a`` taken from the token vocabulary; validated (errors name the key)."""
    model = OmegaConf.to_container(cfg.model, resolve=True)
    d_a = ActionVocab.from_config(tokens_config(cfg.tokens).vocab).size
    if model.get("d_a") not in (None, d_a):
        raise ValueError(f"model.d_a={model['d_a']} does not match the token vocabulary ({d_a} = "
                         "tokens.vocab.n_acc * n_yaw); leave model.d_a=null")
    model["d_a"] = d_a
    model_config(model)
    return model


def build_datamodule(cfg: DictConfig) -> ArmaDataModule:
    loader = cfg.loader
    return ArmaDataModule(split_caches(cfg), int(loader.batch_size), int(loader.num_workers), int(cfg.seed),
                          dict(loader.limit_scenes))


def build_stage(cfg: DictConfig, model_cfg: dict[str, Any]) -> L.LightningModule:
    """The LightningModule of ``cfg.stage`` (its ``_target_``) with the model sizes and the optimizer factory."""
    kwargs = OmegaConf.to_container(cfg.stage, resolve=True)
    cls = get_class(kwargs.pop("_target_"))
    kwargs.pop("name")
    kwargs["optimizer"] = instantiate(cfg.stage.optimizer, _convert_="all")
    return cls(model=model_cfg, **kwargs)


def _instantiate_all(group: DictConfig | None) -> list[Any]:
    return [instantiate(c) for c in (group or {}).values() if c is not None and "_target_" in c]


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and optionally test) the configured stage; returns the run's metrics.json content."""
    L.seed_everything(int(cfg.seed), workers=True)
    model_cfg = resolved_model_config(cfg)
    with open_dict(cfg):
        cfg.model.d_a = model_cfg["d_a"]
    datamodule = build_datamodule(cfg)
    stage = build_stage(cfg, model_cfg)
    loggers = _instantiate_all(cfg.get("logger"))
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=_instantiate_all(cfg.get("callbacks")), logger=loggers)
    out = Path(cfg.paths.output_dir)
    if trainer.is_global_zero:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config_resolved.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    try:
        if cfg.train:
            trainer.fit(stage, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
        if cfg.test:
            best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
            trainer.test(stage, datamodule=datamodule, ckpt_path=best or None)
    finally:
        _finish_wandb(loggers)
    metrics_path = out / "metrics.json"
    return read_metrics(metrics_path) if metrics_path.is_file() else {}


def _finish_wandb(loggers: list[Any]) -> None:
    """Close the wandb run of this job (several Hydra jobs in one process otherwise share one run)."""
    from lightning.pytorch.loggers import WandbLogger

    if any(isinstance(lg, WandbLogger) for lg in loggers):
        import wandb

        wandb.finish()
