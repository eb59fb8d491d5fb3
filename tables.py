"""Rebuild every paper table from run artefacts: `python tables.py [profile=cpu] [root=<folder>]` ->
<root>/tables/tables.{md,tex,json}."""

import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="conf", config_name="tables")
def main(cfg: DictConfig) -> None:
    from arma.experiments.report import run_tables

    run_tables(cfg)


if __name__ == "__main__":
    main()
