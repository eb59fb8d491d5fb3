"""Session fixtures: a tiny SUMO dataset generated once through the real CLI (once per pytest-xdist worker)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from helpers import run_script  # noqa: E402


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist (``make test`` runs one worker per logical CPU), each worker and the processes it starts use
    one intra-op thread: the workers share the cores, and the tests' tiny models run no faster on more."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch

        os.environ["OMP_NUM_THREADS"] = "1"
        torch.set_num_threads(1)


@pytest.fixture(scope="session")
def sumo_tiny_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``<data_dir>`` holding ``sumo_tiny/{train,val,test}``, made by `prepare.py data=sumo_tiny`."""
    data_dir = tmp_path_factory.mktemp("data")
    run_script("prepare.py", "data=sumo_tiny", f"paths.data_dir={data_dir}", f"hydra.run.dir={data_dir}/hydra")
    return data_dir


@pytest.fixture(scope="session")
def sumo_tiny_val(sumo_tiny_root: Path) -> Path:
    return sumo_tiny_root / "sumo_tiny" / "val"


@pytest.fixture(params=["reference", "compiled"])
def kernels(request: pytest.FixtureRequest) -> object:
    """Runs a test with the eager reference kernels and again with the compiled ones (``speed.compile``)."""
    from arma.models.fast import compiled_kernels

    with compiled_kernels(request.param == "compiled") as active:
        assert active == (request.param == "compiled"), "torch.compile is unavailable on this machine"
        yield request.param


def _train_tiny(root: Path, run: Path, *overrides: str) -> Path:
    run_script("train.py", "experiment=tiny", f"paths.data_dir={root}", f"hydra.run.dir={run}",
               "trainer.limit_train_batches=2", "trainer.limit_val_batches=1", "loader.limit_scenes.val=2", *overrides)
    return run / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="session")
def tiny_checkpoints(sumo_tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One tiny checkpoint of every model kind (2 steps each), trained once on sumo_tiny through train.py."""
    runs = tmp_path_factory.mktemp("tiny_runs")
    foundation = _train_tiny(sumo_tiny_root, runs / "foundation")
    staged = f"foundation_ckpt={foundation}"
    return {"foundation": foundation,
            "meta": _train_tiny(sumo_tiny_root, runs / "meta", "stage=meta", staged),
            "long_interval": _train_tiny(sumo_tiny_root, runs / "long_interval", "stage=long_interval", staged),
            "regression": _train_tiny(sumo_tiny_root, runs / "regression", "model=regression", "stage=regression",
                                      "model.future_frames=80")}


@pytest.fixture(scope="session")
def decision_list(sumo_tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The decision benchmark list of sumo_tiny's val split, mined by `evaluate.py eval=decision_list`."""
    path = tmp_path_factory.mktemp("lists") / "decision.json"
    run_script("evaluate.py", "data=sumo_tiny", f"paths.data_dir={sumo_tiny_root}",
               f"hydra.run.dir={path.parent / 'mine'}", "eval=decision_list", f"eval.list={path}")
    return path
