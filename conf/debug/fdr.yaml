# @package _global_
# One train and one val batch. Note: fast_dev_run replaces every logger with a dummy.
trainer:
  fast_dev_run: true
