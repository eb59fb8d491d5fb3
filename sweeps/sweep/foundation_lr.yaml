# @package _global_
# Learning-rate sweep of the foundation stage (the paper uses a fixed 1e-2):
#   python train.py -m --config-dir sweeps +sweep=foundation_lr
hydra:
  sweeper:
    params:
      stage.optimizer.lr: 3e-3,1e-2,3e-2
