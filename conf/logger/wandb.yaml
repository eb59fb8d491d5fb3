# CSV plus Weights & Biases, offline unless you set logger.wandb.offline=false (then it needs network).
defaults:
  - csv
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  offline: true
  project: arma
  name: ${task_name}-${stage.name}
  save_dir: ${paths.output_dir}
  log_model: false
