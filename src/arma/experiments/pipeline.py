"""``python pipeline.py variant=<name> evals=[decision] seed=<s> profile=<cpu|demo|tiny|gpu>``: one cell of the
paper's tables, with everything it needs (the prepared data, the foundation a staged variant starts from, the
variant's training, its evaluations), each found when finished or built, in fixed run directories:

    <paths.log_dir>/paper/<profile.name>/train/<variant>-s<seed>/          train.py run
    <paths.log_dir>/paper/<profile.name>/eval/<task>/<variant>-s<seed>/    evaluate.py run
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from arma.evaluation.decision_list import list_name
from arma.experiments.plan import EVAL_TASKS, Profile, Variant, profile_from, variants_from
from arma.experiments.runs import Job, ensure, run_always
from arma.utils.errors import UserError

log = logging.getLogger(__name__)


def profile_root(log_dir: Path, profile: Profile) -> Path:
    return log_dir / "paper" / profile.name


def train_dir(root: Path, variant: str, seed: int) -> Path:
    return root / "train" / f"{variant}-s{seed}"


def eval_dir(root: Path, task: str, variant: str, seed: int) -> Path:
    return root / "eval" / task / f"{variant}-s{seed}"


def chain(variants: Mapping[str, Variant], name: str) -> list[Variant]:
    """The variant and those it starts from, first trained first."""
    if name not in variants:
        raise UserError(f"variant={name!r}: no such variant (known: {sorted(variants)})")
    out: list[Variant] = []
    while name is not None:
        if any(v.name == name for v in out):
            raise UserError(f"variants.{name}.needs: a cycle ({' -> '.join(v.name for v in out)})")
        out.insert(0, variants[name])
        name = variants[name].needs
    return out


def last_ckpt(root: Path, profile: Profile, variant: str, seed: int) -> Path:
    """The last checkpoint of the training a cell of ``seed`` uses for ``variant``."""
    return train_dir(root, variant, profile.train_seed(variant, seed)) / "checkpoints" / "last.ckpt"


def train_job(root: Path, profile: Profile, variant: Variant, seed: int, common: tuple[str, ...]) -> Job:
    seed = profile.train_seed(variant.name, seed)
    start = () if variant.needs is None else (f"foundation_ckpt={last_ckpt(root, profile, variant.needs, seed)}",)
    overrides = (f"data={profile.data}", f"seed={seed}", *common, *profile.train, *variant.train,
                 *profile.variant_train.get(variant.name, ()), *start)
    return Job("train.py", train_dir(root, variant.name, seed), overrides, finished_key="fit")


def decision_list(scripts: Path, root: Path, profile: Profile, common: tuple[str, ...], dry: bool,
                  in_process: bool = False) -> Path:
    """The benchmark list of the profile's data: the committed ``lists/`` file, else one mined into the profile's
    folder (once; the mining is deterministic)."""
    committed = scripts / "lists" / list_name(profile.data, "val")
    if committed.is_file():
        return committed
    mined = root / "lists" / committed.name
    if not mined.is_file():
        run_always("evaluate.py", [f"data={profile.data}", "eval=decision_list", f"eval.list={mined}", *common,
                                   f"hydra.run.dir={root / 'lists' / 'mining'}"], scripts, dry, in_process)
    return mined


def eval_job(root: Path, profile: Profile, task: str, variant: Variant, seed: int, common: tuple[str, ...]) -> Job:
    ckpt = variant.replay or profile.fixed_checkpoint(variant.name) or last_ckpt(root, profile, variant.name, seed)
    overrides = (f"data={profile.data}", f"eval={task}", f"ckpt={ckpt}", f"seed={seed}", *common,
                 *profile.evaluate.get(task, ()))
    return Job("evaluate.py", eval_dir(root, task, variant.name, seed), overrides)


def run_cell(cfg: DictConfig, scripts: Path) -> dict[str, Any]:
    """Build (or find) every run of one (variant, seed) cell; returns what was done per run directory."""
    variants = variants_from(OmegaConf.to_container(cfg.variants, resolve=True))
    profile = profile_from(OmegaConf.to_container(cfg.profile, resolve=True), variants)
    variants = profile.variants(variants)
    evals = list(cfg.evals)
    bad = [t for t in evals if t not in EVAL_TASKS]
    if bad:
        raise UserError(f"evals: {bad[0]!r} is no evaluation (known: {list(EVAL_TASKS)})")
    for key in ("prepare", "dry_run", "in_process"):
        if not isinstance(cfg[key], bool):
            raise UserError(f"{key}={cfg[key]!r}: expected true or false")
    seed, dry, inline = int(cfg.seed), cfg.dry_run, cfg.in_process
    root = profile_root(Path(cfg.paths.log_dir), profile)
    common = (f"paths.data_dir={cfg.paths.data_dir}",)
    done: dict[str, Any] = {}
    if cfg.prepare:
        run_always("prepare.py", [*profile.prepare, *common, f"hydra.run.dir={root / 'prepare' / profile.data}"],
                   scripts, dry, inline)
    for variant in chain(variants, str(cfg.variant)):
        if variant.replay is not None or profile.fixed_checkpoint(variant.name):  # nothing to train
            continue
        job = train_job(root, profile, variant, seed, common)
        done[str(job.run_dir)] = ensure(job, scripts, dry, inline)
    for task in evals:
        mined = decision_list(scripts, root, profile, common, dry, inline) if task == "decision" else None
        extra = () if mined is None else (f"eval.list={mined}",)
        job = eval_job(root, profile, task, variants[str(cfg.variant)], seed, (*common, *extra))
        done[str(job.run_dir)] = ensure(job, scripts, dry, inline)
    log.info("cell %s seed %d (profile %s): %s", cfg.variant, seed, profile.name, done)
    return done

