# No staged fine-tuning (Table 2 ablation): the meta stage's network and losses, every parameter from scratch.
defaults:
  - meta
  - _self_
name: joint
init: null
freeze: []
