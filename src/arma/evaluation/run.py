"""``python evaluate.py eval=<decision|realism|intent|decision_list> ckpt=<path>``: compose the task from the
config and run it under ``trainer.test`` (``decision_list`` mines the benchmark list and needs no checkpoint)."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from arma.evaluation.config import EvalConfig, eval_config
from arma.evaluation.decision import DecisionTask
from arma.evaluation.decision_list import build_list, write_list
from arma.evaluation.generate import step_function, warn_other_data, warn_release_versions
from arma.evaluation.intent import IntentTask
from arma.evaluation.judge import Bounds
from arma.evaluation.module import EvalModule
from arma.evaluation.realism import RealismTask
from arma.evaluation.results import check_identity, read_done
from arma.evaluation.rollouts import LOG_REPLAY, REPLAYS
from arma.evaluation.task import EvalTask, TaskContext
from arma.kinematics import tokens_config
from arma.models.checkpoint import load_trained
from arma.models.fast import configure_speed
from arma.preprocess.cache import prepared_cache
from arma.training.callbacks import CpuThreads
from arma.utils.errors import UserError

log = logging.getLogger(__name__)

TASKS: dict[str, type[EvalTask]] = {"decision": DecisionTask, "intent": IntentTask, "realism": RealismTask}


def _context(cfg: DictConfig, ecfg: EvalConfig, out: Path) -> TaskContext:
    if cfg.ckpt is None:
        raise UserError(f"ckpt: eval={ecfg.name} needs a checkpoint (ckpt=<run>/checkpoints/last.ckpt, or ckpt=log "
                        "to score the logged futures, ckpt=momentum / constant_velocity for the ego's momentum)")
    nets, replay = None, str(cfg.ckpt)
    if replay in REPLAYS and replay != LOG_REPLAY and (ecfg.protocol != "paper" or ecfg.inject_frames != 1):
        key = "eval.protocol" if ecfg.protocol != "paper" else "eval.inject_frames"
        raise UserError(f"{key}={getattr(ecfg, key[5:])!r}: ckpt={replay} has no control input, so it has no "
                        "injection schedule (its rows are the same under every protocol; drop the key)")
    if replay not in REPLAYS:
        warn_other_data(cfg, Path(str(cfg.ckpt)))
        nets = load_trained(Path(str(cfg.ckpt)))
        warn_release_versions(cfg, nets)
    tokens = tokens_config(cfg.tokens)
    return TaskContext(cfg=ecfg, nets=nets, step_fn=None if nets is None else step_function(cfg, nets),
                       label_cfg=OmegaConf.to_container(cfg.labels, resolve=True), seed=int(cfg.seed),
                       bounds=Bounds(max_acc=float(max(abs(v) for v in tokens.vocab.acc_range)),
                                     max_yaw_rate=float(max(abs(v) for v in tokens.vocab.yaw_range)),
                                     dt=float(tokens.dt)),
                       out=out, replay=replay if nets is None else LOG_REPLAY)


def run_identity(cfg: DictConfig, ctx: TaskContext) -> dict[str, Any]:
    """What a run's records depend on (``eval.limit_scenes`` is not: a resumed run may cover more scenes; nor is
    ``eval.viewer_scenes``, which only adds pages)."""
    values = {f"eval.{k}": v for k, v in dataclasses.asdict(ctx.cfg).items()
              if k not in ("limit_scenes", "viewer_scenes")}
    replayed = ctx.nets is None
    return {"ckpt": ctx.replay if replayed else str(Path(str(cfg.ckpt)).resolve()),
            "stage": ctx.replay if replayed else ctx.nets.stage, "data": str(cfg.data.name),
            "seed": int(cfg.seed), **values}


def check_viewer_scenes(ecfg: EvalConfig, task: EvalTask) -> None:
    """Every ``eval.viewer_scenes`` id is one of the scenes this run evaluates."""
    ids = [item.scenario_id for item in task.items]
    known = set(ids)
    missing = [v for v in ecfg.viewer_scenes if v not in known]
    if missing:
        raise UserError(f"eval.viewer_scenes: {missing[0]!r} is not among the {len(ids)} scenes of this run "
                        f"(eval.list / eval.limit_scenes; e.g. {ids[:3]})")


def mine_list(cfg: DictConfig, ecfg: EvalConfig) -> dict[str, Any]:
    """``eval=decision_list``: mine the split's scenes and write the list file."""
    split_dir = Path(cfg.paths.data_dir) / cfg.data.name / ecfg.split
    doc = build_list(split_dir, OmegaConf.to_container(cfg.labels, resolve=True), ecfg.max_per_class,
                     str(cfg.data.name), ecfg.onset, ecfg.counterfactual)
    path = write_list(doc, Path(str(ecfg.list)))
    log.info("benchmark list %s: %s (available %s)", path, doc["counts"], doc["available"])
    return doc


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Run the configured evaluation; returns what metrics.json holds."""
    ecfg = eval_config(OmegaConf.to_container(cfg.eval, resolve=True))
    if ecfg.name == "decision_list":
        return mine_list(cfg, ecfg)
    L.seed_everything(int(cfg.seed), workers=True)
    configure_speed(cfg.get("speed"))
    out = Path(cfg.paths.output_dir)
    ctx = _context(cfg, ecfg, out)
    cls = TASKS[ecfg.name]
    task = cls(ctx, cls.scenes(prepared_cache(cfg, ecfg.split), ecfg))
    check_viewer_scenes(ecfg, task)
    out.mkdir(parents=True, exist_ok=True)
    identity = run_identity(cfg, ctx)
    check_identity(out, identity)
    (out / "config_resolved.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    resumed, _ = read_done(out)
    wanted = {item.key for item in task.items}
    resumed = [r for r in resumed if r["key"] in wanted]
    module = EvalModule(task, out, ecfg.batch_size, resumed)
    loggers = [instantiate(c) for c in (cfg.get("logger") or {}).values() if c is not None and "_target_" in c]
    for logger in loggers:  # what tables.py needs to tell a wandb run apart: the config and what was evaluated
        logger.log_hyperparams({"config": {**OmegaConf.to_container(cfg, resolve=True), "eval_identity": identity}})
    trainer: L.Trainer = instantiate(cfg.trainer, logger=loggers, callbacks=[CpuThreads()])
    log.info("eval=%s: %d scenes (%d already done), %s", ecfg.name, len(task.items), len(resumed),
             dataclasses.asdict(ecfg))
    if module.todo:
        trainer.test(module)
    else:  # every scene was done by an earlier run: the summary from their records
        module.feed_resumed()
        module.summary = module.summarise(0.0, 0.0)
        module.write(module.summary)
    return module.summary
