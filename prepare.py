"""Build a prepared dataset: `python prepare.py data=sumo` (default) or `data=womd data.raw_dir=...`."""

import hydra
from omegaconf import DictConfig

from arma.utils.cli import user_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="prepare")
def main(cfg: DictConfig) -> None:
    with user_errors():  # a user's mistake: one line and exit 2; a bug: its traceback
        from arma.config import check_config
        from arma.data.prepare import run_prepare

        check_config(cfg, "prepare")  # a wrong type or unknown key fails here, naming it
        run_prepare(cfg)


if __name__ == "__main__":
    main()
