csv:
  _target_: arma.training.loggers.CSVLogger  # Lightning's, keeping a resumed run's earlier rows
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
  flush_logs_every_n_steps: 1   # each logged row reaches the file (a killed run keeps them up to its checkpoint)
