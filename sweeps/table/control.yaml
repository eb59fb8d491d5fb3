# @package _global_
# The control rows of decision following: the logged futures, the two momentum extrapolations, the foundation
# (no meta-action input) and the staged meta model, on the same scenes and seeds (follow rate injected and not,
# injection gain, counterfactual follow rate). The replays train nothing.
# python pipeline.py -m --config-dir sweeps +table=control [profile=cpu]
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      variant: log,momentum,constant_velocity,foundation,meta
      seed: "0"
evals: [decision]
