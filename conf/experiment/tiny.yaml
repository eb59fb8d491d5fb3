# @package _global_
# Seconds-long smoke run on data=sumo_tiny with a small model (tests use it).
defaults:
  - override /data: sumo_tiny
model:
  d_model: 16
  num_heads: 2
  num_env_layers: 1
  num_time_layers: 1
  num_meta_layers: 1
  dropout: 0.1
loader:
  batch_size: 2
speed:
  compile: false               # compiling would take longer than the run
trainer:
  max_epochs: 1
  log_every_n_steps: 1         # a handful of batches per epoch: log every one
