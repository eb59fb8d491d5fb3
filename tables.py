"""Rebuild every paper table from run artefacts: `python tables.py [profile=cpu] [root=<folder>]` ->
<root>/tables/tables.{md,tex,json}."""

import hydra
from omegaconf import DictConfig

from arma.utils.cli import user_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="tables")
def main(cfg: DictConfig) -> None:
    with user_errors():  # a user's mistake: one line and exit 2; a bug: its traceback
        from arma.experiments.report import run_tables

        run_tables(cfg)


if __name__ == "__main__":
    main()
