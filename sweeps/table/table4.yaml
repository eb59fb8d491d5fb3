# @package _global_
# Table 4, per-class mAP with and without HistMA (the joint runs of Table 2: finished ones are skipped).
# python pipeline.py -m --config-dir sweeps +table=table4
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      variant: joint,joint_nohist
      seed: 0,1
evals: [decision]
