_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: cpu
devices: 1
max_epochs: 3
gradient_clip_val: 1.0
deterministic: true
log_every_n_steps: 10
num_sanity_val_steps: 0
use_distributed_sampler: false   # the DataModule's sampler splits the data across ranks itself (resumable)
plugins:
  - _target_: arma.training.checkpoint_io.AtomicCheckpointIO
limit_train_batches: 1.0
limit_val_batches: 1.0
limit_test_batches: 1.0
