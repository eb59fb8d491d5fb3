# @package _global_
# A few batches per epoch, loggers kept.
trainer:
  max_epochs: 2
  limit_train_batches: 3
  limit_val_batches: 2
  limit_test_batches: 2
