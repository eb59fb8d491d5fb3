# @package _global_
# Table 1, meta-action formulation: Reg + LI, AR + LI, AR + AR (recall, precision, mAP).
# python pipeline.py -m --config-dir sweeps +table=table1 [profile=cpu] [seed=0,1,2]
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      variant: regression,long_interval,joint
      seed: 0,1
evals: [decision]
