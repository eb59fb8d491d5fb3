# @package _global_
# Paper settings (App. D.3): D = 64, 3 fusion and 3 temporal layers, Adan lr 1e-2, 64 scenes per batch
# (8 per GPU on 8 GPUs), on WOMD.
defaults:
  - override /data: womd
  - override /trainer: ddp_gpu
model:
  map_neighbors: 0             # every map token, as the paper
  dropout: 0.1
  agent_feature_frequencies: 0  # the raw agent features
  prev_token: false            # no previous-token embedding: the paper's agent tokens
  leader_features: false       # no leader features: the paper's agent tokens
loader:
  batch_size: 8
  num_workers: 8
  limit_scenes: {train: null, val: null, test: null}
trainer:
  max_epochs: 32
