"""Typed configs: every preset of every group (and every sweep) composes, lands where it should, passes its entry
point's schema and builds its Trainer and stage; one bad value per group fails at start naming the key."""

from __future__ import annotations

import dataclasses
import inspect
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch
from helpers import ROOT, run_script
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import ConfigCompositionException
from hydra.utils import get_class
from lightning.pytorch.utilities.model_helpers import is_overridden
from omegaconf import DictConfig, OmegaConf

from arma.config import ConfigError, check_config, plain_config
from arma.config.schema import APPS, Trainer
from arma.config.validate import schema_fields
from arma.kinematics import TokensConfig
from arma.labels import NUM_META_ACTIONS, LabelConfig
from arma.models import ModelConfig
from arma.preprocess.map_tokens import MapTokenConfig
from arma.preprocess.sample import SelectionConfig
from arma.rollout.sampling import SamplingConfig
from arma.training.datamodule import ArmaDataModule
from arma.training.run import build_stage, build_trainer, resolved_model_config

CONF, SWEEPS = ROOT / "conf", ROOT / "sweeps"
ENTRY_POINTS = sorted(p.stem for p in CONF.glob("*.yaml"))
NO_SCHEMA_YET = {"pipeline", "tables"}  # new entry points: compose-checked only until arma.config.schema.APPS has them
GLOBAL_GROUPS = {"experiment", "debug"}  # presets that must be `# @package _global_`: they set keys of other groups
EXTRA_GROUPS = {"hydra/launcher": ("train",)}  # Hydra's own group, named by no defaults list (slurm reads trainer.*)
SWEEP_APPS = {"sweep": "train", "table": "pipeline"}  # sweeps/<folder>/ -> the entry point it sweeps
REQUIRED = {"generate": ("ckpt=none.ckpt",)}  # `???` keys an entry point needs set
PATHS = ("root_dir", "data_dir", "log_dir", "output_dir")  # set by every test (nothing written into the repo)
COMPANIONS = {("stage", "regression"): ("model=regression",), ("model", "regression"): ("stage=regression",)}
EXPECTED = {  # a few landed values spelled out (beside the generic check that every leaf of a preset lands)
    ("train", "debug", "fdr"): {"trainer.fast_dev_run": True},
    ("train", "debug", "overfit"): {"trainer.overfit_batches": 1, "callbacks.model_checkpoint.monitor": None},
    ("train", "experiment", "tiny"): {"model.d_model": 16, "data.name": "sumo_tiny", "speed.compile": False},
    ("train", "experiment", "paper"): {"data.source": "womd", "trainer.strategy": "ddp", "model.map_neighbors": 0},
    ("train", "experiment", "release_meta"): {"stage.name": "meta", "stage.onset_advance": 30, "stage.freeze": [
        "foundation.agent_encoder", "foundation.map_encoder", "foundation.fusion"]},
    ("train", "experiment", "release_joint"): {"stage.name": "joint", "stage.freeze": [], "trainer.max_steps": 8000,
                                               "stage.onset_weight": 5.0},
    ("train", "experiment", "release_joint_nohist"): {"stage.name": "joint", "model.hist_ma": False},
    ("train", "experiment", "release_long_interval"): {"stage.name": "long_interval", "model.hist_ma": False,
                                                       "stage.env_cache": True, "stage.onset_advance": 0},
    ("train", "experiment", "release_regression"): {"model.kind": "regression", "stage.name": "regression"},
    ("train", "trainer", "ddp_cpu"): {"trainer.strategy": "ddp_fork", "trainer.devices": 2},
    ("train", "stage", "long_interval"): {"stage.name": "long_interval", "model.hist_ma": False,
                                          "stage.init.required": True},
    ("train", "model", "regression"): {"model.kind": "regression", "model.num_modes": 6},
    ("train", "logger", "wandb"): {"logger.csv.name": "csv", "logger.wandb.name": "train-foundation"},
    ("evaluate", "logger", "wandb"): {"logger.wandb.name": "evaluate-decision"},
    ("train", "hydra/launcher", "slurm"): {"hydra.launcher.tasks_per_node": 8, "hydra.launcher.nodes": 1},
}


@pytest.fixture(autouse=True)
def _torch_flags() -> Iterator[None]:
    """Trainer(deterministic=...) sets process-wide torch flags: put them back for the tests after these."""
    flags = torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled()
    benchmark = torch.backends.cudnn.benchmark
    yield
    torch.use_deterministic_algorithms(flags[0], warn_only=flags[1])
    torch.backends.cudnn.benchmark = benchmark


def _compose(app: str, tmp_path: Path, *overrides: str) -> DictConfig:
    paths = [f"paths.{key}={ROOT if key == 'root_dir' else tmp_path / key}" for key in PATHS]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(app, overrides=[*paths, *REQUIRED.get(app, ()), *overrides], return_hydra_config=True)


def _groups(app: str) -> set[str]:
    """The config groups the defaults list of ``conf/<app>.yaml`` names."""
    entries = OmegaConf.to_container(OmegaConf.load(CONF / f"{app}.yaml")).get("defaults", [])
    return {key.removeprefix("override ") for entry in entries if isinstance(entry, dict) for key in entry}


GROUPS = sorted({str(p.parent.relative_to(CONF)) for p in CONF.rglob("*.yaml") if p.parent != CONF})
APPS_OF = {group: [app for app in ENTRY_POINTS if group in _groups(app)] + list(EXTRA_GROUPS.get(group, ()))
           for group in GROUPS}
PRESETS = [(app, group, p.stem) for group in GROUPS for app in APPS_OF[group]
           for p in sorted((CONF / group).glob("*.yaml"))]


def _leaves(node: dict[str, Any], path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    for key, value in node.items():
        if not path and key == "defaults":
            continue
        if isinstance(value, dict) and value:
            yield from _leaves(value, (*path, key))
        else:
            yield (*path, key), value


def _assert_landed(cfg: DictConfig, preset: Path, package: tuple[str, ...]) -> None:
    """Every value the preset file sets is in the composed config, under ``package`` (raw, before resolving)."""
    composed = OmegaConf.to_container(cfg, resolve=False, enum_to_str=True)
    for path, value in _leaves(OmegaConf.to_container(OmegaConf.load(preset), resolve=False)):
        if (*package, *path) in {("paths", key) for key in PATHS}:
            continue  # the test's own paths
        node: Any = composed
        for key in (*package, *path):
            assert isinstance(node, dict) and key in node, f"{preset.name}: {'.'.join((*package, *path))} missing"
            node = node[key]
        assert node == value, f"{preset.name}: {'.'.join((*package, *path))} = {node!r}, the preset sets {value!r}"


def _package(group: str, preset: Path) -> tuple[str, ...]:
    is_global = group in GLOBAL_GROUPS or preset.read_text().startswith("# @package _global_")
    return () if is_global else tuple(group.split("/"))


def test_every_group_and_entry_point_is_covered() -> None:
    assert set(ENTRY_POINTS) == set(APPS) | NO_SCHEMA_YET
    assert all(APPS_OF[group] for group in GROUPS), [g for g in GROUPS if not APPS_OF[g]]
    assert {"debug", "experiment", "stage", "trainer", "logger", "hydra/launcher"} <= set(GROUPS)
    assert len(PRESETS) >= 60


@pytest.mark.parametrize(("app", "group", "preset"), PRESETS, ids=["-".join(p) for p in PRESETS])
def test_preset_composes_lands_validates_and_builds(app: str, group: str, preset: str, tmp_path: Path) -> None:
    path = CONF / group / f"{preset}.yaml"
    cfg = _compose(app, tmp_path, f"{group}={preset}", *COMPANIONS.get((group, preset), ()))
    _assert_landed(cfg, path, _package(group, path))
    assert not GLOBAL_GROUPS & set(cfg)  # a global preset leaves no key of its own group behind
    for key, value in EXPECTED.get((app, group, preset), {}).items():
        assert OmegaConf.select(cfg, key) == value, key
    if app in NO_SCHEMA_YET:
        return
    check_config(cfg, app)
    if "trainer" in cfg:
        kwargs = {k: v for k, v in plain_config(cfg)["trainer"].items() if k != "_target_"}
        inspect.signature(L.Trainer).bind(**kwargs)  # every key is a Trainer argument
        if cfg.trainer.accelerator == "cpu" or torch.cuda.is_available():
            trainer, loggers = build_trainer(cfg)
            assert trainer.max_epochs == (1 if cfg.trainer.get("fast_dev_run") else cfg.trainer.max_epochs)
            assert len(loggers) == len(cfg.get("logger") or {})
            assert trainer.default_root_dir == str(tmp_path / "output_dir")
            assert trainer.num_devices == cfg.trainer.devices and trainer.num_nodes == cfg.trainer.num_nodes
    if app == "train":
        stage = build_stage(cfg, resolved_model_config(cfg))
        assert type(stage) is get_class(cfg.stage._target_) and stage.cfg.d_c == NUM_META_ACTIONS
        assert stage.cfg.d_model == cfg.model.d_model and stage.hparams["name"] == cfg.stage.name
        assert not is_overridden("transfer_batch_to_device", stage)  # else Lightning notes it beside a DataModule


def test_the_datamodule_moves_batches() -> None:
    assert is_overridden("transfer_batch_to_device", ArmaDataModule({}, batch_size=1, num_workers=0, seed=0))


SWEEP_FILES = sorted(SWEEPS.glob("*/*.yaml"))


def test_every_sweep_folder_has_an_entry_point() -> None:
    assert {p.parent.name for p in SWEEP_FILES} <= set(SWEEP_APPS)
    assert any(p.parent.name == "sweep" for p in SWEEP_FILES)


@pytest.mark.parametrize("path", SWEEP_FILES, ids=[f"{p.parent.name}-{p.stem}" for p in SWEEP_FILES])
def test_sweep_composes_and_every_swept_value_validates(path: Path, tmp_path: Path) -> None:
    """`python <app>.py -m --config-dir sweeps +<folder>=<name>`: the sweep lands, and each value it sweeps composes
    and passes the entry point's schema."""
    app, group = SWEEP_APPS[path.parent.name], path.parent.name
    sweep = (f"hydra.searchpath=[file://{SWEEPS}]", f"+{group}={path.stem}")
    cfg = _compose(app, tmp_path, *sweep)
    _assert_landed(cfg, path, _package(group, path))
    params = OmegaConf.to_container(cfg.hydra.sweeper.params)
    assert params, f"{path.name} sweeps nothing"
    for key, values in params.items():
        override = OverridesParser.create().parse_overrides([f"{key}={values}"])[0]
        swept = list(override.sweep_string_iterator()) if override.is_sweep_override() else [str(values)]
        for value in swept:
            one = _compose(app, tmp_path, *sweep, f"{key}={value}")
            if app not in NO_SCHEMA_YET:
                check_config(one, app)


BAD = [  # (entry point, overrides, what the error starts with): a wrong type and an unknown key per group
    ("train", ["trainer.max_epochs=abc"], "trainer.max_epochs='abc': expected int | null"),
    ("train", ["+trainer.max_epoch=3"], "trainer.max_epoch: unknown key"),
    ("train", ["trainer.deterministic=maybe"], "trainer.deterministic='maybe'"),
    ("prepare", ["data.sim.duration=abc"], "data.sim.duration='abc': expected float"),
    ("prepare", ["+data.sim.steps=3"], "data.sim.steps: unknown key"),
    ("prepare", ["data.window.max_agents=1.5"], "data.window.max_agents=1.5: expected int"),
    ("prepare", ["data.source=carla"], "data.source='carla': must be one of ['sumo', 'womd']"),
    ("prepare", ["data=womd", "data.on_error=ignore"], "data.on_error='ignore': must be one of ['raise', 'skip']"),
    ("prepare", ["num_workers=two"], "num_workers='two': expected int"),
    ("train", ["model.d_model=abc"], "model.d_model='abc': expected int"),
    ("train", ["+model.d_modle=32"], "model.d_modle: unknown key"),
    ("train", ["model.d_c=5"], "model.d_c=5 does not match the meta-action classes (8"),
    ("train", ["model.d_a=5"], "model.d_a=5 does not match the token vocabulary (825"),
    ("train", ["stage.scheduler_interval=hour"], "stage.scheduler_interval='hour': must be one of ['step', 'epoch']"),
    ("train", ["+stage.lr=3"], "stage.lr: unknown key"),
    ("train", ["stage.optimizer.lr=abc"], "stage.optimizer.lr='abc': expected float"),
    ("train", ["stage=meta", "stage.init.new=predictor."], "stage.init.new='predictor.': expected list of str"),
    ("train", ["loader.batch_size=eight"], "loader.batch_size='eight': expected int"),
    ("train", ["+loader.limit_scenes.tarin=3"], "loader.limit_scenes.tarin: unknown key"),
    ("train", ["speed.compile=maybe"], "speed.compile='maybe': expected bool"),
    ("train", ["seed=abc"], "seed='abc': expected int"),
    ("train", ["+sede=1"], "sede: unknown key"),
    ("train", ["+paths.cache_dir=x"], "paths.cache_dir: unknown key"),
    ("train", ["callbacks.model_checkpoint.save_top_k=abc"], "callbacks.model_checkpoint.save_top_k='abc'"),
    ("train", ["+callbacks.model_checkpoint.every=3"], "callbacks.model_checkpoint.every: unknown key"),
    ("train", ["logger=wandb", "logger.wandb.offline=maybe"], "logger.wandb.offline='maybe': expected bool"),
    ("train", ["+logger.csv.path=x"], "logger.csv.path: unknown key"),
    ("evaluate", ["eval.num_rollouts=abc"], "eval.num_rollouts='abc': expected int"),
    ("evaluate", ["+eval.rollouts=3"], "eval.rollouts: unknown key"),
    ("evaluate", ["eval=realism", "eval.ego=replay"], "eval.ego='replay': must be one of"),
    ("evaluate", ["+trainer.devises=2"], "trainer.devises: unknown key"),
    ("evaluate", ["eval=realism", "+eval.viewer_scenes=[a]"], "eval.viewer_scenes: only eval=decision writes"),
    ("generate", ["num_rollouts=abc"], "num_rollouts='abc': expected int"),
    ("generate", ["+sampling.temprature=0.5"], "sampling.temprature: unknown key"),
    ("generate", ["sampling.top_p=2.0"], "sampling.top_p=2.0: must be in (0, 1]"),
    ("prepare", ["tokens.vocab.n_acc=abc"], "tokens.vocab.n_acc='abc': expected int"),
    ("prepare", ["+tokens.vocab.n_ac=25"], "tokens.vocab.n_ac: unknown key"),
    ("prepare", ["tokens.vocab.acc_range=[6.0]"], "tokens.vocab.acc_range=[6.0]: expected 2 values"),
    ("prepare", ["labels.eps_v=abc"], "labels.eps_v='abc': expected float"),
    ("prepare", ["+labels.matching.kk=3"], "labels.matching.kk: unknown key"),
    ("prepare", ["preprocess.map.num_points=abc"], "preprocess.map.num_points='abc': expected int"),
    ("prepare", ["+preprocess.max_agent=3"], "preprocess.max_agent: unknown key"),
    ("prepare", ["preprocess.map.num_points=1"], "preprocess.map.num_points=1 must be >= 2"),
]


@pytest.mark.parametrize(("app", "overrides", "message"), BAD, ids=[" ".join(b[1]) for b in BAD])
def test_bad_value_fails_naming_the_key(app: str, overrides: list[str], message: str, tmp_path: Path) -> None:
    cfg = _compose(app, tmp_path, *overrides)
    with pytest.raises(ValueError, match=f"^{re.escape(message)}"):
        check_config(cfg, app)


def test_several_bad_values_are_all_named(tmp_path: Path) -> None:
    cfg = _compose("train", tmp_path, "trainer.max_epochs=abc", "+data.sim.steps=3", "loader.batch_size=eight")
    with pytest.raises(ConfigError) as err:
        check_config(cfg, "train")
    assert sorted(line.split(":")[0] for line in str(err.value).splitlines()) == \
        ["data.sim.steps", "loader.batch_size='eight'", "trainer.max_epochs='abc'"]


def test_hydra_launcher_is_typed_by_its_plugin(tmp_path: Path) -> None:
    with pytest.raises(ConfigCompositionException, match=re.escape("hydra.launcher.tasks_per_node=abc")):
        _compose("train", tmp_path, "hydra/launcher=slurm", "hydra.launcher.tasks_per_node=abc")


@pytest.mark.slow
@pytest.mark.parametrize(("script", "overrides", "message"), [
    ("train.py", ["trainer.max_epochs=abc"], "trainer.max_epochs='abc': expected int | null"),
    ("prepare.py", ["data=sumo_tiny", "+data.sim.steps=3"], "data.sim.steps: unknown key"),
])
def test_entry_point_exits_before_any_work(script: str, overrides: list[str], message: str, tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = run_script(script, *overrides, f"paths.data_dir={tmp_path / 'data'}", f"hydra.run.dir={run}", check=False)
    assert proc.returncode != 0 and f"ConfigError: {message}" in proc.stderr.strip().splitlines()[-1]
    assert "Seed set" not in proc.stdout + proc.stderr and "prepare.py data=" not in proc.stderr  # no work began
    assert not (tmp_path / "data").exists() and not (run / "config_resolved.yaml").exists()


def _plain(value: Any) -> Any:
    """Tuples as lists, recursively (the YAML side has lists)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return [_plain(v) for v in value] if isinstance(value, list | tuple) else value


def test_dataclass_defaults_equal_the_yaml(tmp_path: Path) -> None:
    """One source of defaults: a ModelConfig() / TokensConfig() / LabelConfig() built in a notebook is what
    train.py builds from conf/ (``speed`` is exempt: each entry point picks its own, documented in its YAML)."""
    cfg = _compose("train", tmp_path)
    model, defaults = resolved_model_config(cfg), dataclasses.asdict(ModelConfig())
    assert model == {k: _plain(defaults[k]) for k in model}
    assert set(defaults) - set(model) == {"num_agent_types", "num_map_types", "num_signal_states", "num_modes",
                                          "future_frames"}  # codes of arma.data.codes, and model=regression's:
    regression = resolved_model_config(_compose("train", tmp_path, "model=regression", "stage=regression"))
    assert {k: regression[k] for k in ("num_modes", "future_frames")} == \
        {k: defaults[k] for k in ("num_modes", "future_frames")}
    values = plain_config(cfg)
    assert values["tokens"] == _plain(dataclasses.asdict(TokensConfig()))
    assert values["labels"] == _plain(dataclasses.asdict(LabelConfig()))
    assert values["preprocess"]["map"] == dataclasses.asdict(MapTokenConfig())
    assert values["preprocess"]["max_agents"] == SelectionConfig().max_agents
    samplings = [plain_config(_compose("generate", tmp_path))["sampling"]]
    samplings += [plain_config(_compose("evaluate", tmp_path, f"eval={p.stem}"))["eval"].get("sampling")
                  for p in sorted((CONF / "eval").glob("*.yaml"))]
    assert all(s == dataclasses.asdict(SamplingConfig()) for s in samplings if s is not None) and len(samplings) > 3


def test_trainer_schema_keys_are_trainer_arguments() -> None:
    hints, required = schema_fields(Trainer)
    assert required == {"_target_"}
    assert set(hints) - {"_target_"} <= set(inspect.signature(L.Trainer).parameters)


PROFILES = sorted(p.stem for p in (CONF / "profile").glob("*.yaml"))


@pytest.mark.parametrize("name", PROFILES)
def test_every_run_of_a_profile_composes_and_validates(name: str, tmp_path: Path) -> None:
    """The prepare / train / evaluate commands `pipeline.py profile=<name>` would run, for every variant and task,
    compose and pass their entry point's schema (a profile override of a key the config lacks fails here)."""
    from arma.experiments.pipeline import eval_job, train_job
    from arma.experiments.plan import EVAL_TASKS, profile_from, variants_from

    cfg = _compose("pipeline", tmp_path, f"profile={name}")
    variants = variants_from(OmegaConf.to_container(cfg.variants, resolve=True))
    profile = profile_from(OmegaConf.to_container(cfg.profile, resolve=True), variants)
    variants = profile.variants(variants)
    raw = ("data.raw_dir=/womd",) if profile.data == "womd" else ()  # the one `???` key of a data group
    check_config(_compose("prepare", tmp_path, *profile.prepare, *raw), "prepare")
    trained = [v for v in variants.values() if v.replay is None]  # a replay variant trains nothing
    jobs = [train_job(tmp_path, profile, v, 1, ()) for v in trained]
    jobs += [eval_job(tmp_path, profile, task, v, 1, ()) for task in EVAL_TASKS for v in variants.values()]
    for job in jobs:
        check_config(_compose(Path(job.script).stem, tmp_path, *job.overrides, *raw), Path(job.script).stem)
    assert len(jobs) == len(trained) + len(variants) * len(EVAL_TASKS) and len(trained) < len(variants)
