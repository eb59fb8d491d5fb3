# @package _global_
# The released joint model (release/joint.ckpt; Table 2 "no staged fine-tuning"): the meta stage's network and
# losses, HistMA on, every parameter trained from scratch for the foundation's run length and schedule.
#   python train.py experiment=release_joint hydra.run.dir=outputs/release/joint
defaults:
  - release_foundation
  - override /stage: joint
  - _self_
