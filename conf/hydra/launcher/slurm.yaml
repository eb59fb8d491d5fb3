# Multi-node on SLURM: python train.py -m hydra/launcher=slurm trainer=ddp_gpu trainer.num_nodes=2
defaults:
  - submitit_slurm
nodes: ${trainer.num_nodes}
tasks_per_node: 8
gpus_per_node: 8
cpus_per_task: 8
mem_gb: 400
timeout_min: 4320
