# @package _global_
# How many nearest map tokens each agent reads (0 = all, as the paper):
#   python train.py -m --config-dir sweeps +sweep=map_neighbors
hydra:
  sweeper:
    params:
      model.map_neighbors: 16,32,0
