# python pipeline.py variant=<name> [evals=[decision,realism]] [seed=0] [profile=cpu|demo|tiny|gpu] [dry_run=true]
# python pipeline.py -m --config-dir sweeps +table=table1     (one sweep per paper table, sweeps/table/)
# Builds (or finds, when finished with the same overrides) the runs one cell needs, in fixed directories:
#   ${paths.log_dir}/paper/<profile.name>/train/<variant>-s<seed>/  and  .../eval/<task>/<variant>-s<seed>/
# An interrupted chain resumes: a finished run is skipped, a killed training resumes from its last.ckpt, a killed
# evaluation from its per-scene results. python tables.py profile=<name> rebuilds the tables from those runs.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - profile: cpu

task_name: pipeline
variant: meta
evals: [decision]          # decision | realism | intent, run on the variant's last checkpoint
seed: 0                    # training and evaluation seed of every run of the cell
prepare: true              # run prepare.py first (it skips complete shards and caches)
dry_run: false             # log the commands, run nothing
in_process: false          # true: each job's entry point runs in this process (not one with DDP, a launcher or
                           # wandb), saving the ~10 s of importing torch and Lightning per job (small profiles)

# The models of the tables: train.py overrides, and the variant whose last checkpoint a staged run starts from.
variants:
  foundation: {train: [stage=foundation]}
  meta: {train: [stage=meta], needs: foundation}                               # AR + AR, HistMA, staged
  meta_nohist: {train: [stage=meta, model.hist_ma=false], needs: foundation}
  joint: {train: [stage=joint]}                                                # AR + AR, HistMA, joint
  joint_nohist: {train: [stage=joint, model.hist_ma=false]}
  long_interval: {train: [stage=long_interval], needs: foundation}             # AR + LI, staged on a frozen foundation
  regression: {train: [model=regression, stage=regression]}                    # Reg + LI
  # The control rows (sweeps/table/control.yaml): no training, scored as evaluate.py ckpt=<replay>.
  log: {replay: log}                                                           # the logged futures
  momentum: {replay: momentum}                                                 # constant speed + yaw rate
  constant_velocity: {replay: constant_velocity}                               # constant speed, straight
