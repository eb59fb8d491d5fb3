# @package _global_
# The released joint model without HistMA (release/joint_nohist.ckpt; Table 2's HistMA ablation): as
# experiment=release_joint with the meta-action predictor reading the state history alone.
#   python train.py experiment=release_joint_nohist hydra.run.dir=outputs/release/joint_nohist
defaults:
  - release_joint
  - _self_
model:
  hist_ma: false
