# @package _global_
# The released joint model (release/joint.ckpt; Table 2 "no staged fine-tuning"): the meta stage's network and
# losses, HistMA on, every parameter trained from scratch for the foundation's run length and schedule, with the
# release meta model's loss switches (onset weight 5, onset advance 30), so staged vs joint differs in the stage only.
#   python train.py experiment=release_joint hydra.run.dir=outputs/release/joint
defaults:
  - release_foundation
  - override /stage: joint
  - _self_
stage:
  onset_weight: 5.0
  onset_advance: 30
