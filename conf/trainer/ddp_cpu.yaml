# Two processes on CPU with gloo. ddp_fork: plain ddp re-launches the whole command, which breaks under
# Hydra multirun, joblib / submitit launchers and pytest.
defaults:
  - cpu
strategy: ddp_fork
devices: 2
