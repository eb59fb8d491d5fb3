"""Controllable rollouts of one scene: `python generate.py ckpt=<run>/checkpoints/last.ckpt scene=val/3
'inject=[{agent: ego, frame: 10, action: left_lane_change, frames: 40}]'` -> rollouts.npz, rollouts.png."""

import hydra
from omegaconf import DictConfig

from arma.utils.cli import user_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="generate")
def main(cfg: DictConfig) -> None:
    with user_errors():  # a user's mistake: one line and exit 2; a bug: its traceback
        from arma.config import check_config
        from arma.evaluation.generate import run_generate

        check_config(cfg, "generate")  # a wrong type or unknown key fails here, naming it
        run_generate(cfg)


if __name__ == "__main__":
    main()
