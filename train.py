"""Train a stage: `python train.py` (foundation on the default SUMO data), `stage=...`, `trainer=ddp_cpu`, ..."""

import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    from arma.training.run import train

    train(cfg)


if __name__ == "__main__":
    main()
