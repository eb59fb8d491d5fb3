# python evaluate.py eval=<decision|realism|intent|decision_list> ckpt=<run>/checkpoints/last.ckpt [trainer=ddp_cpu]
#   [eval.limit_scenes=20] [eval.num_rollouts=4] [data=sumo_tiny] [logger=wandb]
# Writes metrics.json, metrics.csv, per_scene.csv and per_scene/rank-*.jsonl to
# ${paths.log_dir}/evaluate/runs/<time>; rerunning with the same hydra.run.dir resumes (scenes done are skipped).
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: sumo
  - tokens: ctra
  - labels: default
  - preprocess: default
  - trainer: cpu
  - logger: csv
  - eval: decision

task_name: evaluate
# A checkpoint of train.py (any stage); eval=decision_list needs none.
ckpt: null
seed: 0
trainer:
  enable_checkpointing: false   # evaluation trains nothing (and Lightning's note on checkpoints stays away)
speed:
  compile: false           # true: compiled rotary kernels (pays ~20-40 s of compiling; worth it for long evals)
