"""Session fixtures: a tiny SUMO dataset generated once through the real CLI."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from helpers import run_script  # noqa: E402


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
