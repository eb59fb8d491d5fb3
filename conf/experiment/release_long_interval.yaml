# @package _global_
# The released long-interval AR baseline (release/long_interval.ckpt; Table 1 "AR + LI"): one meta-action per agent
# for the whole future, staged on the released foundation like experiment=release_meta (the same frozen environment
# encoder, temporal layers trained), for the same steps. The frame-level loss switches do not apply: its one label
# per interval has no maneuver starts to weigh or move.
#   python train.py experiment=release_long_interval hydra.run.dir=outputs/release/long_interval
defaults:
  - release_meta
  - override /stage: long_interval
  - _self_
stage:
  onset_weight: 1.0
  onset_advance: 0
