# @package _global_
# Table 2, HistMA x staged fine-tuning: no HistMA / joint, HistMA / joint, HistMA / staged (recall, precision,
# mAP, training time per epoch). python pipeline.py -m --config-dir sweeps +table=table2
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      variant: joint_nohist,joint,meta
      seed: 0,1
evals: [decision]
