"""One cell of the paper's tables with everything it needs: `python pipeline.py variant=meta evals=[decision]`;
every table: `python pipeline.py -m --config-dir sweeps +table=table2` (sweeps/table/)."""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from arma.utils.cli import user_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="pipeline")
def main(cfg: DictConfig) -> None:
    with user_errors():  # a user's mistake: one line and exit 2; a bug: its traceback
        from arma.experiments.pipeline import run_cell

        run_cell(cfg, Path(__file__).resolve().parent)


if __name__ == "__main__":
    main()
