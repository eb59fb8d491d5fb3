# python prepare.py data=<source>  — builds ${paths.data_dir}/${data.name}/<split>/
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: sumo
  - tokens: ctra
  - labels: default
  - preprocess: default

seed: 0
# Worker processes for shard jobs (simulations, TFRecord files).
num_workers: 2
# Recompute shards that are already complete.
overwrite: false
