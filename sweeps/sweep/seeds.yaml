# @package _global_
# Three seeds of one configuration (for error bars):
#   python train.py -m --config-dir sweeps +sweep=seeds [other overrides]
hydra:
  sweeper:
    params:
      seed: 0,1,2
