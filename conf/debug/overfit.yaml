# @package _global_
# Overfit one batch: the loss must fall towards zero.
trainer:
  max_epochs: 50
  overfit_batches: 1
  limit_val_batches: 0
callbacks:
  model_checkpoint:
    monitor: null
