"""`python train.py`: compose the DataModule, the stage, loggers and callbacks from the config, then fit."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from arma.kinematics import ActionVocab, tokens_config
from arma.labels.meta_action import NUM_META_ACTIONS
from arma.models.config import model_config
from arma.models.fast import checked_precision, configure_speed
from arma.training.callbacks import StepLogRow, read_metrics
from arma.training.datamodule import ArmaDataModule, split_caches, split_shards
from arma.training.foundation_runs import resolve_foundation
from arma.training.loggers import CSVLogger
from arma.training.stages.base import StageBase
from arma.utils.errors import MissingInputError, UserError

log = logging.getLogger(__name__)


def resolved_model_config(cfg: DictConfig) -> dict[str, Any]:
    """``cfg.model`` with ``d_a`` taken from the token vocabulary and ``d_c`` from the meta-action classes;
    validated (errors name the key)."""
    model = OmegaConf.to_container(cfg.model, resolve=True)
    vocab = ActionVocab.from_config(tokens_config(cfg.tokens).vocab)
    derived = {"d_a": (vocab.size, "the token vocabulary ({} = tokens.vocab.n_acc * n_yaw)"),
               "d_c": (NUM_META_ACTIONS, "the meta-action classes ({} in arma.labels.MetaAction)"),
               "acc_bins": (vocab.acc_bins.tolist(), "the token vocabulary's acceleration bins {}"),
               "yaw_bins": (vocab.yaw_bins.tolist(), "the token vocabulary's yaw-rate bins {}")}
    for key, (value, source) in derived.items():
        if model.get(key) not in (None, value):
            raise UserError(f"model.{key}={model[key]} does not match {source.format(value)}; "
                            f"leave model.{key}=null")
        model[key] = value
    model_config(model)
    return model


def build_datamodule(cfg: DictConfig) -> ArmaDataModule:
    loader = cfg.loader
    return ArmaDataModule(split_caches(cfg), int(loader.batch_size), int(loader.num_workers), int(cfg.seed),
                          dict(loader.limit_scenes), loader.get("bucket_batches", 0), split_shards(cfg))


def build_stage(cfg: DictConfig, model_cfg: dict[str, Any]) -> StageBase:
    """The LightningModule of ``cfg.stage`` (its ``_target_``) with the model sizes, optimizer and scheduler."""
    kwargs = OmegaConf.to_container(cfg.stage, resolve=True)
    cls = get_class(kwargs.pop("_target_"))
    kwargs["optimizer"] = instantiate(cfg.stage.optimizer, _convert_="all")
    scheduler = cfg.stage.get("scheduler")
    kwargs["scheduler"] = None if scheduler is None else instantiate(scheduler, _convert_="all")
    return cls(model=model_cfg, **kwargs)


def resolve_init(cfg: DictConfig, resume: str | None) -> None:
    """Fill ``stage.init.ckpt`` of a stage that must start from a foundation (``stage.init.required``); a resumed
    run keeps the one it started from (recorded in its checkpoint)."""
    init = cfg.stage.get("init")
    if init is None or not init.get("required", False):
        return
    if resume:
        hparams = torch.load(resume, map_location="cpu", weights_only=False).get("hyper_parameters", {})
        path = (hparams.get("init") or {}).get("ckpt")
    else:
        overrides = list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []
        path = str(resolve_foundation(init.get("ckpt"), Path(cfg.paths.log_dir) / "train", str(cfg.data.name),
                                      OmegaConf.to_container(cfg.model, resolve=True), overrides,
                                      str(cfg.stage.name)).resolve())
    with open_dict(cfg):
        cfg.foundation_ckpt = cfg.stage.init.ckpt = path


def resume_path(cfg: DictConfig) -> str | None:
    """``ckpt_path``, with ``last`` resolved to the run's newest ``checkpoints/last*.ckpt``; none there fails."""
    path = cfg.get("ckpt_path")
    if path != "last":
        if path and not Path(path).is_file():
            raise MissingInputError(f"ckpt_path={path}: no such checkpoint")
        return path
    folder = Path(cfg.paths.output_dir) / "checkpoints"
    found = sorted(folder.glob("last*.ckpt"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise MissingInputError(f"ckpt_path=last: no last*.ckpt in {folder} to resume from; pass "
                                "hydra.run.dir=<the run's directory>, or drop ckpt_path to start afresh")
    log.info("resuming from %s", found[-1])
    return str(found[-1])


def run_config(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config the loggers record, plus the Hydra job (name, number, command-line overrides) under
    Hydra, so runs of a sweep can be told apart."""
    config = OmegaConf.to_container(cfg, resolve=True)
    if HydraConfig.initialized():
        hydra = HydraConfig.get()
        config["hydra"] = {"job": hydra.job.name, "num": OmegaConf.select(hydra, "job.num", default=None),
                           "mode": hydra.mode.name, "overrides": list(hydra.overrides.task)}
    return config


def _instantiate_all(group: DictConfig | None) -> list[Any]:
    return [instantiate(c) for c in (group or {}).values() if c is not None and "_target_" in c]


def build_trainer(cfg: DictConfig) -> tuple[L.Trainer, list[Any]]:
    """The Lightning Trainer of ``cfg.trainer`` with the configured callbacks and loggers; (trainer, loggers)."""
    loggers = _instantiate_all(cfg.get("logger"))
    return instantiate(cfg.trainer, callbacks=_instantiate_all(cfg.get("callbacks")), logger=loggers), loggers


def keep_logged_rows(loggers: list[Any], resume: str) -> None:
    """The CSV loggers keep the rows their file holds up to the step of the checkpoint the run resumes from, and
    the row of the checkpoint's own batch (which a kill may have kept from the file)."""
    state = torch.load(resume, map_location="cpu", weights_only=False, mmap=True)
    for logger in loggers:
        if isinstance(logger, CSVLogger):
            logger.keep_until(int(state.get("global_step", 0)), state.get(StepLogRow.KEY))


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and optionally test) the configured stage; returns the run's metrics.json content."""
    L.seed_everything(int(cfg.seed), workers=True)
    configure_speed(cfg.get("speed"))
    if "precision" in cfg.trainer:
        with open_dict(cfg):
            cfg.trainer.precision = checked_precision(cfg.trainer.precision, str(cfg.trainer.get("accelerator")))
    model_cfg = resolved_model_config(cfg)
    with open_dict(cfg):
        for key in ("d_a", "d_c", "acc_bins", "yaw_bins"):
            cfg.model[key] = model_cfg[key]
    resume = resume_path(cfg)
    resolve_init(cfg, resume)
    datamodule = build_datamodule(cfg)
    stage = build_stage(cfg, model_cfg)
    if cfg.train and not resume:
        stage.load_init()
    trainer, loggers = build_trainer(cfg)
    if resume:
        keep_logged_rows(loggers, resume)
    out = Path(cfg.paths.output_dir)
    if trainer.is_global_zero:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config_resolved.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    stage.run_config = run_config(cfg)  # logged by every logger in the stage's setup, inside the training processes
    try:
        if cfg.train:
            trainer.fit(stage, datamodule=datamodule, ckpt_path=resume)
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
