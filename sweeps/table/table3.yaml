# @package _global_
# Table 3, foundation (FM) vs controllable model (CM, staged): Waymo sim-agents realism and minADE.
# python pipeline.py -m --config-dir sweeps +table=table3
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      variant: foundation,meta
      seed: 0,1
evals: [realism]
