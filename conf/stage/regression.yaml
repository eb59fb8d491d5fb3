# Regression baseline (paper Eq. 3, UniAD-style): the scene encoder over the history, K trajectories regressed at
# once conditioned on a command (the long-interval meta-action), mode and command classifiers, winner-take-all.
# Needs model=regression:  python train.py model=regression stage=regression
defaults:
  - foundation
  - _self_
name: regression
_target_: arma.training.stages.regression.RegressionStage
