# python train.py [stage=foundation|meta|joint|long_interval|regression] [trainer=ddp_cpu] [logger=wandb] [experiment=...] [debug=...]
# Defaults order decides what overrides what: this file (_self_) first, then the groups, then
# experiment and debug last, so an experiment or debug preset overrides everything above it.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: sumo
  - tokens: ctra
  - labels: default
  - preprocess: default
  - model: arma
  - stage: foundation
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - experiment: null
  - debug: null

task_name: train
seed: 0
# Resume: a checkpoint path, or "last" with hydra.run.dir=<the run's output dir>.
ckpt_path: null
# stage=meta / long_interval: the foundation checkpoint to start from (null = the newest finished foundation run
# under ${paths.log_dir}/train on the same data with the same model sizes).
foundation_ckpt: null
train: true
test: false

speed:
  compile: true          # compiled (fused) rotary kernels; false = the eager reference. Falls back with a warning

loader:
  batch_size: 4          # scenes per batch and process (paper: 64 on 8 GPUs); 4 learns most per minute on 2 cores
  num_workers: 0         # DataLoader worker processes
  bucket_batches: 16     # batches sorted by agent count together (less padding); 0 = plain shuffled batches
  limit_scenes:          # N scenes of a split spread evenly over it (every network; null = all); CPU-sized
    train: 1728          # 432 steps at batch 4: one epoch, ~15 minutes on 2 cores (README, Training)
    val: 128
    test: null
