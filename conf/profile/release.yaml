# make paper PROFILE=release: the released SUMO models (release/*.ckpt) evaluated, nothing trained, on the default
# SUMO val split: decision following on the full v2 list (control rows, counterfactual targets), realism on 64
# scenes x 32 rollouts, intent. Hours on 2 cores (docs/reproducing.md); a checkpoint not released yet fails naming
# the ones that are. The paths are relative to the project root (where the chain runs its entry points).
name: release
data: sumo
prepare: [data=sumo, data.splits.train.sims_per_network=1, "~data.splits.test"]
train: []
checkpoints:
  foundation: release/foundation.ckpt
  meta: release/meta.ckpt
  joint: release/joint.ckpt
  joint_nohist: release/joint_nohist.ckpt
  long_interval: release/long_interval.ckpt
  regression: release/regression.ckpt
evaluate:
  decision: []
  realism: [eval.limit_scenes=64, eval.num_rollouts=32]
  intent: []
