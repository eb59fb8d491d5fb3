"""Evaluate a checkpoint: `python evaluate.py eval=decision|realism|intent ckpt=<run>/checkpoints/last.ckpt`;
`python evaluate.py eval=decision_list` mines the decision benchmark's scene list."""

import hydra
from omegaconf import DictConfig

from arma.utils.cli import user_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    with user_errors():  # a user's mistake: one line and exit 2; a bug: its traceback
        from arma.config import check_config
        from arma.evaluation.run import evaluate

        check_config(cfg, "evaluate")  # a wrong type or unknown key fails here, naming it
        evaluate(cfg)


if __name__ == "__main__":
    main()
