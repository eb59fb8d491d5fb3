# @package _global_
# The released regression baseline (release/regression.ckpt; Table 1 "Reg + LI"): the UniAD-style network of
# model=regression trained from scratch for the foundation's run length and schedule.
#   python train.py experiment=release_regression hydra.run.dir=outputs/release/regression
defaults:
  - release_foundation
  - override /model: regression
  - override /stage: regression
  - _self_
