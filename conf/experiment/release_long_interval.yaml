# @package _global_
# The released long-interval AR baseline (release/long_interval.ckpt; Table 1 "AR + LI"): one meta-action per agent
# for the whole future, staged on the released foundation like experiment=release_meta, for the same steps.
#   python train.py experiment=release_long_interval hydra.run.dir=outputs/release/long_interval
defaults:
  - release_meta
  - override /stage: long_interval
  - _self_
