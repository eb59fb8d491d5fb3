_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: cpu
devices: 1
max_epochs: 1                    # one epoch of the CPU-limited train scenes (loader.limit_scenes.train)
max_steps: -1                    # -1 = no step limit (the pipeline profiles count steps)
gradient_clip_val: 1.0
deterministic: true
log_every_n_steps: 10
check_val_every_n_epoch: 1       # validate after every N-th training epoch
num_sanity_val_steps: 0
use_distributed_sampler: false   # the DataModule's sampler splits the data across ranks itself (resumable)
plugins:
  - _target_: arma.training.checkpoint_io.AtomicCheckpointIO
num_nodes: 1                     # ddp_gpu on several nodes: trainer.num_nodes=N (hydra/launcher=slurm reads it)
limit_train_batches: null        # null = every batch (Lightning's 1.0, without its note that 1.0 was chosen)
limit_val_batches: null
limit_test_batches: null
