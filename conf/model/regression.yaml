# Regression baseline network (stage=regression): the ARMA scene encoder sizes plus the decoder's.
defaults:
  - arma
  - _self_
kind: regression
num_modes: 6                   # K trajectories per agent
future_frames: 80              # frames 11..90 regressed at once
