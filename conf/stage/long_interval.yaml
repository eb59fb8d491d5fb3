# @package _global_
# Long-interval AR baseline (paper Eq. 4): one meta-action per agent for the whole future (the cache's
# long-interval label), predicted once at the current frame from the state history and injected unchanged at every
# frame from the current one on. Staged like stage=meta (frozen foundation), so Table 1 isolates the formulation.
defaults:
  - /stage/meta@stage
  - _self_
stage:
  name: long_interval
  _target_: arma.training.stages.meta.LongIntervalStage
model:
  hist_ma: false               # one label per interval: there is no meta-action history to feed
