"""`train.py` as a researcher runs it: logging, checkpoints, exact resume, DDP on CPU, wandb offline, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from helpers import run_script
from omegaconf import OmegaConf

pytestmark = pytest.mark.slow


def _train(data_root: Path, run_dir: Path, *overrides: str, check: bool = True):
    return run_script("train.py", "experiment=tiny", f"paths.data_dir={data_root}", f"hydra.run.dir={run_dir}",
                      "trainer.limit_train_batches=3", "trainer.limit_val_batches=2", "loader.limit_scenes.val=4",
                      *overrides, check=check)


def _weights(ckpt: Path) -> dict[str, torch.Tensor]:
    return torch.load(ckpt, map_location="cpu", weights_only=False)["state_dict"]


def test_run_writes_logs_checkpoints_and_summary(sumo_tiny_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    _train(sumo_tiny_root, run)
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["global_step"] == 3
    assert 0 < metrics["fit"]["val/loss"] < 10 and 0 <= metrics["fit"]["val/token_acc"] <= 1
    assert metrics["fit"]["val/token_top5"] >= metrics["fit"]["val/token_acc"]
    assert (run / "checkpoints" / "last.ckpt").is_file() and Path(metrics["best_checkpoint"]).is_file()
    csv = (run / "csv" / "metrics.csv").read_text().splitlines()
    assert "val/loss" in csv[0] and len(csv) > 1
    assert "d_a: 825" in (run / "config_resolved.yaml").read_text()


def test_resume_from_last_matches_an_uninterrupted_run(sumo_tiny_root: Path, tmp_path: Path) -> None:
    straight, split = tmp_path / "straight", tmp_path / "split"
    _train(sumo_tiny_root, straight, "trainer.max_epochs=2")
    _train(sumo_tiny_root, split, "trainer.max_epochs=1")
    _train(sumo_tiny_root, split, "trainer.max_epochs=2", "ckpt_path=last")
    a, b = _weights(straight / "checkpoints" / "last.ckpt"), _weights(split / "checkpoints" / "last.ckpt")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert json.loads((split / "metrics.json").read_text())["global_step"] == 6


def test_ddp_on_cpu_ranks_agree(sumo_tiny_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "ddp"
    _train(sumo_tiny_root, run, "trainer=ddp_cpu", "trainer.limit_val_batches=1")
    ranks = [json.loads((run / f"metrics.rank{r}.json").read_text()) for r in (0, 1)]
    assert all(m["world_size"] == 2 for m in ranks)
    assert ranks[0]["fit"]["val/loss"] == pytest.approx(ranks[1]["fit"]["val/loss"], rel=1e-6)
    assert ranks[0]["global_step"] == ranks[1]["global_step"] == 3


def test_wandb_logger_runs_offline(sumo_tiny_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "wandb"
    _train(sumo_tiny_root, run, "logger=wandb", "trainer.limit_train_batches=1", "trainer.limit_val_batches=1")
    assert list((run / "wandb").glob("offline-run-*"))
    assert (run / "csv" / "metrics.csv").is_file()


def test_bad_model_config_fails_naming_the_key(sumo_tiny_root: Path, tmp_path: Path) -> None:
    proc = _train(sumo_tiny_root, tmp_path / "bad", "model.d_model=30", check=False)
    assert proc.returncode != 0 and "model.d_model" in proc.stderr


def test_checkpoint_of_another_shape_lists_the_keys(sumo_tiny_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "small"
    _train(sumo_tiny_root, run, "trainer.limit_train_batches=1", "trainer.limit_val_batches=1")
    proc = _train(sumo_tiny_root, tmp_path / "big", "model.d_model=32",
                  f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", check=False)
    assert proc.returncode != 0
    assert "shape mismatch" in proc.stderr and "foundation.head" in proc.stderr


def test_missing_cache_names_the_command(tmp_path: Path) -> None:
    proc = _train(tmp_path / "nothing", tmp_path / "run", check=False)
    assert proc.returncode != 0 and "python prepare.py data=sumo_tiny" in proc.stderr


def test_killed_run_resumes_to_the_same_weights(sumo_tiny_root: Path, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    from helpers import ROOT, clean_env

    args = ["experiment=tiny", f"paths.data_dir={sumo_tiny_root}", "trainer.limit_train_batches=4",
            "trainer.limit_val_batches=1", "loader.limit_scenes.val=2", "trainer.max_epochs=3"]
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    run_script("train.py", *args, f"hydra.run.dir={straight}")
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *args, f"hydra.run.dir={killed}"], cwd=ROOT,
                            env=clean_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = killed / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 300
    while not last.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, "training finished before it could be killed"
    assert not list(killed.glob("metrics.json"))
    run_script("train.py", *args, f"hydra.run.dir={killed}", "ckpt_path=last")
    a, b = _weights(straight / "checkpoints" / "last.ckpt"), _weights(last)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_sweep_runs_one_job_per_value(sumo_tiny_root: Path, tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    run_script("train.py", "-m", "--config-dir", "sweeps", "+sweep=foundation_lr", "experiment=tiny",
               f"paths.data_dir={sumo_tiny_root}", f"hydra.sweep.dir={sweep}", "trainer.limit_train_batches=1",
               "trainer.limit_val_batches=1", "loader.limit_scenes.val=2")
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name.isdigit())
    assert [p.name for p in jobs] == ["0", "1", "2"]
    assert all(json.loads((p / "metrics.json").read_text())["global_step"] == 1 for p in jobs)
    lrs = {float(OmegaConf.load(p / "config_resolved.yaml").stage.optimizer.lr) for p in jobs}
    assert lrs == {3e-3, 1e-2, 3e-2}
