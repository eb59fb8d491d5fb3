# CSV plus Weights & Biases, offline unless you set logger.wandb.offline=false (then it needs network).
defaults:
  - csv
wandb:
  _target_: arma.training.loggers.WandbLogger
  offline: true
  project: arma
  name: ${task_name}-${oc.select:stage.name,${oc.select:eval.name,run}}  # train-<stage>, evaluate-<eval>
  save_dir: ${paths.output_dir}
  log_model: false
