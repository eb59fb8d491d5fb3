model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "best-epoch{epoch:03d}-step{step:06d}"
  monitor: val/loss
  mode: min
  save_top_k: 1
  save_last: true
  auto_insert_metric_name: false
  enable_version_counter: false
step_checkpoint:               # last.ckpt every N optimizer steps too (not before a validation): resumes mid-epoch
  _target_: arma.training.callbacks.StepCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  every_n_train_steps: 10
  save_top_k: 0
  save_last: true
  enable_version_counter: false  # one last.ckpt, whichever callback wrote it last
rich_progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
metrics_json:
  _target_: arma.training.callbacks.MetricsJson
  path: ${paths.output_dir}/metrics.json
elapsed_time:
  _target_: arma.training.callbacks.ElapsedTime
rng_state:
  _target_: arma.training.callbacks.RngState
cpu_threads:
  _target_: arma.training.callbacks.CpuThreads
step_log_row:                  # a step checkpoint carries its batch's logged row (Lightning logs it after saving)
  _target_: arma.training.callbacks.StepLogRow
