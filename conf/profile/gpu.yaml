# The paper's settings (App. D.3) on WOMD: D = 64, 3 + 3 layers, Adan lr 1e-2, 64 scenes per batch on 8 GPUs
# (experiment=paper), the full 661-scene-sized decision list and 32 rollouts per realism scene.
# SLURM: python pipeline.py -m --config-dir sweeps +table=table2 profile=gpu hydra/launcher=slurm
name: gpu
data: womd
prepare: [data=womd]
train: [experiment=paper]
variant_train:
  regression: [experiment=paper]
evaluate:
  decision: [trainer=gpu, eval.num_rollouts=10]
  realism: [trainer=ddp_gpu, eval.num_rollouts=32]
  intent: [trainer=gpu]
