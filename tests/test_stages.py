"""The meta-action stages and baselines as a researcher runs them: staged (frozen foundation), joint, HistMA,
long-interval and regression, their logs, the foundation look-up, and the errors a wrong set-up gives."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
import torch
from helpers import run_script
from omegaconf import OmegaConf

from arma.models.checkpoint import load_trained
from arma.training.foundation_runs import newest_foundation_run

pytestmark = pytest.mark.slow

LIMITS = ("trainer.limit_train_batches=2", "trainer.limit_val_batches=2", "loader.limit_scenes.val=4")


def _train(data_root: Path, run_dir: Path, *overrides: str, check: bool = True):
    return run_script("train.py", "experiment=tiny", f"paths.data_dir={data_root}", f"hydra.run.dir={run_dir}",
                      f"paths.log_dir={run_dir.parent / 'logs'}", *LIMITS, *overrides, check=check)


def _state(ckpt: Path) -> dict[str, torch.Tensor]:
    return torch.load(ckpt, map_location="cpu", weights_only=False)["state_dict"]


def _metrics(run: Path) -> dict:
    return json.loads((run / "metrics.json").read_text())


@pytest.fixture(scope="module")
def foundation(sumo_tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny foundation run; returns its last checkpoint."""
    run = tmp_path_factory.mktemp("stages") / "foundation"
    _train(sumo_tiny_root, run)
    return run / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="module")
def meta_run(sumo_tiny_root: Path, foundation: Path) -> Path:
    """`stage=meta model.hist_ma=false` (the design card's command) started from ``foundation``."""
    run = foundation.parents[1].parent / "meta_nohist"
    _train(sumo_tiny_root, run, "stage=meta", "model.hist_ma=false", f"foundation_ckpt={foundation}")
    return run


def test_staged_run_keeps_every_foundation_tensor_bit_identical(foundation: Path, meta_run: Path) -> None:
    before, after = _state(foundation), _state(meta_run / "checkpoints" / "last.ckpt")
    found = [k for k in after if k.startswith("foundation.")]
    assert sorted(found) == sorted(before)
    assert all(torch.equal(before[k], after[k]) for k in found)
    new = [k for k in after if not k.startswith("foundation.")]
    assert any(k.startswith("predictor.") for k in new) and any(k.startswith("injector.") for k in new)
    assert not any(k.startswith("predictor.embed") for k in new)  # hist_ma=false: no meta-action history table
    injector = [k for k in new if k.startswith("injector.tables")]
    assert any(after[k].abs().sum() > 0 for k in injector)  # the injector trained away from its zero start


def test_staged_run_logs_what_table_2_needs(foundation: Path, meta_run: Path) -> None:
    metrics = _metrics(meta_run)
    fit = metrics["fit"]
    assert metrics["stage"] == "meta" and metrics["init_checkpoint"] == str(foundation.resolve())
    assert fit["train/epoch_seconds"] > 0 and fit["train/agent_frames_per_s"] > 0
    assert fit["train/agent_frames_per_s"] == pytest.approx(fit["train/agent_frames"] / fit["train/epoch_seconds"],
                                                            rel=1e-3)
    assert 0 <= fit["val/meta_acc"] <= 1 and 0 <= fit["val/token_acc"] <= 1
    assert fit["val/loss"] == pytest.approx(fit["val/meta_loss"] + fit["val/action_loss"], rel=1e-5)
    f1 = {k: v for k, v in fit.items() if k.startswith("val/meta_f1/")}
    assert "val/meta_f1/keep_lane" in f1 and all(0 <= v <= 1 for v in f1.values())
    assert fit["val/meta_f1_macro"] == pytest.approx(sum(f1.values()) / len(f1), rel=1e-5)
    header = (meta_run / "csv" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"val/meta_acc", "val/meta_f1/keep_lane", "train/epoch_seconds", "train/agent_frames_per_s"} <= set(header)
    hparams = OmegaConf.load(meta_run / "csv" / "hparams.yaml")
    assert hparams.config.stage.name == "meta" and hparams.config.model.hist_ma is False
    assert hparams.config.stage.init.ckpt == str(foundation.resolve())


def test_staged_run_without_a_foundation_prints_the_command(sumo_tiny_root: Path, tmp_path: Path) -> None:
    proc = _train(sumo_tiny_root, tmp_path / "meta", "stage=meta", "model.hist_ma=false", check=False)
    assert proc.returncode != 0
    assert "python train.py stage=foundation experiment=tiny" in proc.stderr
    assert "model.hist_ma" not in proc.stderr.split("python train.py stage=foundation")[1].splitlines()[0]
    assert not (tmp_path / "meta" / "checkpoints").exists()


def test_default_foundation_is_the_newest_matching_finished_run(foundation: Path, meta_run: Path,
                                                                sumo_tiny_root: Path) -> None:
    logs = meta_run.parent / "logs" / "train" / "runs"
    logs.mkdir(parents=True, exist_ok=True)
    for name, age in (("older", 200), ("newer", 100), ("unfinished", 0), ("meta", 0)):
        run = logs / name
        (run / "checkpoints").mkdir(parents=True)
        (run / "checkpoints" / "last.ckpt").write_bytes(b"x")
        source = meta_run if name == "meta" else foundation.parents[1]
        (run / "config_resolved.yaml").write_text((source / "config_resolved.yaml").read_text())
        fit = {} if name == "unfinished" else {"fit": {}}
        (run / "metrics.json").write_text(json.dumps({**fit, "best_checkpoint": None}))
        os.utime(run / "metrics.json", (1e9 - age, 1e9 - age))
    model = OmegaConf.to_container(OmegaConf.load(foundation.parents[1] / "config_resolved.yaml").model)
    assert newest_foundation_run(logs.parent, "sumo_tiny", model) == logs / "newer" / "checkpoints" / "last.ckpt"
    assert newest_foundation_run(logs.parent, "sumo", model) is None
    assert newest_foundation_run(logs.parent, "sumo_tiny", {**model, "d_model": 32}) is None
    assert model["prev_token"] and model["prev_token_lags"] > 1
    assert newest_foundation_run(logs.parent, "sumo_tiny", {**model, "prev_token_lags": 1}) is None  # other weights
    for key, other in (("agent_feature_frequencies", model["agent_feature_frequencies"] + 1),
                       ("leader_features", not model["leader_features"])):  # both shape the agent encoder's MLP
        assert newest_foundation_run(logs.parent, "sumo_tiny", {**model, key: other}) is None, key
    plain = logs / "plain"  # the newest run: no previous-token input, saved before prev_token_lags existed
    shutil.copytree(logs / "newer", plain)
    cfg = OmegaConf.load(plain / "config_resolved.yaml")
    cfg.model.prev_token = False
    del cfg.model["prev_token_lags"]
    OmegaConf.save(cfg, plain / "config_resolved.yaml")
    for lags in (1, model["prev_token_lags"]):  # without the input its lags shape nothing
        query = {**model, "prev_token": False, "prev_token_lags": lags}
        assert newest_foundation_run(logs.parent, "sumo_tiny", query) == plain / "checkpoints" / "last.ckpt"
    assert newest_foundation_run(logs.parent, "sumo_tiny", model) == logs / "newer" / "checkpoints" / "last.ckpt"
    shutil.rmtree(plain)
    run = meta_run.parent / "picked"
    proc = _train(sumo_tiny_root, run, "stage=meta", "trainer.limit_train_batches=0", check=False)
    assert proc.returncode != 0  # the picked checkpoint is a fake: the error names it
    assert "stage.init.ckpt=" in proc.stderr and "newer/checkpoints/last.ckpt" in proc.stderr


def test_init_from_another_shape_lists_the_keys(sumo_tiny_root: Path, foundation: Path, tmp_path: Path) -> None:
    proc = _train(sumo_tiny_root, tmp_path / "wide", "stage=meta", "model.d_model=32", f"foundation_ckpt={foundation}",
                  check=False)
    assert proc.returncode != 0 and "shape mismatch foundation.head" in proc.stderr


def test_hist_ma_of_the_other_kind_fails_naming_the_key(sumo_tiny_root: Path, meta_run: Path, tmp_path: Path) -> None:
    proc = _train(sumo_tiny_root, tmp_path / "resume", "stage=meta", "model.hist_ma=true",
                  f"foundation_ckpt={meta_run / 'checkpoints' / 'last.ckpt'}", check=False)
    assert proc.returncode != 0 and "model.hist_ma=true" in proc.stderr and "model.hist_ma=false" in proc.stderr


def test_chain_joint_hist_ma_long_interval_regression_generate(sumo_tiny_root: Path, foundation: Path,
                                                               tmp_path: Path) -> None:
    """Every model kind trains from the CLI, writes a checkpoint and metrics.json, and generates."""
    runs = {"meta_hist": ("stage=meta", "model.hist_ma=true", f"foundation_ckpt={foundation}"),
            "joint": ("stage=joint", "stage.scheduler={_target_: arma.training.schedules.warmup_cosine, "
                      "_partial_: true, total_steps: null, warmup_steps: 1, final_ratio: 0.25}"),
            "long_interval": ("stage=long_interval", f"foundation_ckpt={foundation}"),
            "regression": ("model=regression", "stage=regression", "model.future_frames=80")}
    for name, overrides in runs.items():
        _train(sumo_tiny_root, tmp_path / name, *overrides)
        metrics = _metrics(tmp_path / name)
        assert metrics["global_step"] == 2 and metrics["stage"] == name.replace("_hist", "")
        assert 0 <= metrics["fit"]["val/meta_acc"] <= 1
        nets = load_trained(tmp_path / name / "checkpoints" / "last.ckpt")
        assert nets.stage == metrics["stage"]
    ckpt = torch.load(tmp_path / "joint" / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    # total_steps: null took the run's 2 steps: 1 of warm-up, then the cosine's end after the second
    assert ckpt["optimizer_states"][0]["param_groups"][0]["lr"] == pytest.approx(1e-2 * 0.25)
    joint = ckpt["state_dict"]
    base = _state(foundation)
    assert not all(torch.equal(base[k], joint[k]) for k in base)  # joint trains the foundation too
    assert "predictor.embed.weight" in _state(tmp_path / "meta_hist" / "checkpoints" / "last.ckpt")
    assert _metrics(tmp_path / "regression")["fit"]["val/min_ade"] > 0
    for name in runs:
        out = tmp_path / f"generate_{name}"
        run_script("generate.py", f"ckpt={tmp_path / name / 'checkpoints' / 'last.ckpt'}", "data=sumo_tiny",
                   f"paths.data_dir={sumo_tiny_root}", f"hydra.run.dir={out}", "scene=val/0", "num_rollouts=2",
                   "num_steps=80", "inject=[{agent: ego, frame: 10, action: keep_lane, frames: 80}]")
        assert (out / "rollouts.npz").is_file() and (out / "rollouts.png").is_file()


def test_long_interval_needs_hist_ma_false(sumo_tiny_root: Path, foundation: Path, tmp_path: Path) -> None:
    proc = _train(sumo_tiny_root, tmp_path / "li", "stage=long_interval", "model.hist_ma=true",
                  f"foundation_ckpt={foundation}", check=False)
    assert proc.returncode != 0 and "model.hist_ma=true" in proc.stderr


def test_regression_stage_needs_the_regression_model(sumo_tiny_root: Path, tmp_path: Path) -> None:
    proc = _train(sumo_tiny_root, tmp_path / "reg", "stage=regression", check=False)
    assert proc.returncode != 0 and "model.kind='arma'" in proc.stderr and "model=regression" in proc.stderr


def test_ddp_metrics_are_synced_across_ranks(sumo_tiny_root: Path, tmp_path: Path) -> None:
    """Test-split metrics of the same weights under 2-process DDP equal one process's (states synced, not per rank)."""
    common = ("stage=joint", "train=false", "test=true", "loader.batch_size=1")
    _train(sumo_tiny_root, tmp_path / "one", *common)
    _train(sumo_tiny_root, tmp_path / "ddp", *common, "trainer=ddp_cpu")
    one = _metrics(tmp_path / "one")["test"]
    ranks = [json.loads((tmp_path / "ddp" / f"metrics.rank{r}.json").read_text())["test"] for r in (0, 1)]
    names = ["test/meta_acc", "test/token_acc", "test/token_top5", "test/meta_f1/keep_lane", "test/meta_f1_macro",
             "test/agent_frames"]
    for name in names:
        assert ranks[0][name] == pytest.approx(one[name], rel=1e-5), name
        assert ranks[1][name] == pytest.approx(one[name], rel=1e-5), name
    # The loss goes through Lightning's sync_dist: the mean of each rank's agent-frame-weighted mean, which is not
    # the mean over all agent-frames when the ranks hold different totals (README, known limitation).
    assert ranks[0]["test/loss"] == ranks[1]["test/loss"] == pytest.approx(one["test/loss"], rel=1e-3)


def test_resumed_staged_run_keeps_its_foundation(sumo_tiny_root: Path, foundation: Path, meta_run: Path,
                                                 tmp_path: Path) -> None:
    """`ckpt_path=last` on a staged run resumes without looking for a foundation and records the original one."""
    run = tmp_path / "resumed"
    _train(sumo_tiny_root, run, "stage=meta", f"foundation_ckpt={foundation}", "model.hist_ma=false")
    resumed = _train(sumo_tiny_root, run, "stage=meta", "model.hist_ma=false", "ckpt_path=last",
                     "trainer.max_epochs=2")
    assert "Restored all states from the checkpoint" in resumed.stdout
    metrics = _metrics(run)
    assert metrics["global_step"] == 4 and metrics["init_checkpoint"] == str(foundation.resolve())
