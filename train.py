"""Train a stage: `python train.py` (foundation on the default SUMO data), `stage=...`, `trainer=ddp_cpu`, ..."""

import hydra
from omegaconf import DictConfig

from arma.utils.cli import user_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    with user_errors():  # a user's mistake: one line and exit 2; a bug: its traceback
        from arma.config import check_config
        from arma.training.run import train

        check_config(cfg, "train")  # a wrong type or unknown key fails here, naming it
        train(cfg)


if __name__ == "__main__":
    main()
