# All GPUs of a node (set trainer.num_nodes for several nodes; see hydra/launcher/slurm).
defaults:
  - gpu
strategy: ddp
devices: -1
num_nodes: 1
