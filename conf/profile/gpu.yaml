# The paper's settings (App. D.3) on WOMD: D = 64, 3 + 3 layers, Adan lr 1e-2, 64 scenes per batch on 8 GPUs
# (experiment=paper), the full 661-scene-sized decision list and 32 rollouts per realism scene.
# SLURM: python pipeline.py -m --config-dir sweeps +table=table2 profile=gpu hydra/launcher=slurm
name: gpu
data: womd
# WOMD's testing split is history only (its future is hidden): the training cache cannot label it and no
# evaluation of the tables reads it, so it is left out (prepare it alone: python prepare.py data=womd
# data.raw_dir=... '~data.splits.train' '~data.splits.val' preprocess.enabled=false).
prepare: [data=womd, "~data.splits.test"]
train: [experiment=paper]
variant_train:
  regression: [experiment=paper]
evaluate:
  decision: [trainer=gpu, eval.num_rollouts=10]
  realism: [trainer=ddp_gpu, eval.num_rollouts=32]
  intent: [trainer=gpu]
