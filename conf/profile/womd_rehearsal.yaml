# make paper PROFILE=womd_rehearsal: the chain of profile=gpu (data=womd, experiment=paper sizes, every variant,
# decision following on a list mined by the labeler alone, realism with 32 rollouts and the sim-agents submission
# export, tables.py) on a WOMD-format rehearsal dataset made here from SUMO scenes
# (scripts/make_womd_rehearsal.py, into $ARMA_WOMD_REHEARSAL, default /tmp/arma-womd-rehearsal), on 2 CPU cores.
# What differs from gpu.yaml: the trainer (ddp_cpu, 2 processes, for every training and evaluation, where gpu.yaml
# runs gpu / ddp_gpu); the lengths: 2 optimizer steps of 2 scenes per process (the paper: 8), 8 decision scenes
# (spread over the list: every class) x 2 rollouts, 2 realism scenes; the eager kernels (speed.compile=false:
# compiling costs ~40 s of CPU per run, and the compiled kernels under CUDA are scripts/gpu_smoke.sh's to check);
# loader.num_workers=0 (2 cores); the export's placeholder metadata (a WOMD user sets their own eval.submission.*).
# It checks the wiring and measures nothing.
name: womd_rehearsal
data: womd
prepare: [data=womd, "data.raw_dir=${oc.env:ARMA_WOMD_REHEARSAL,/tmp/arma-womd-rehearsal}/scenario", "~data.splits.test"]
train: [experiment=paper, trainer=ddp_cpu, trainer.max_epochs=1, trainer.max_steps=2, trainer.limit_val_batches=1,
        loader.batch_size=2, loader.limit_scenes.train=8, loader.limit_scenes.val=4, loader.num_workers=0,
        speed.compile=false, "callbacks.rich_progress_bar=null"]
variant_train:
  regression: [experiment=paper]
evaluate:
  decision: [trainer=ddp_cpu, eval.num_rollouts=2, eval.limit_scenes=8]
  realism: [trainer=ddp_cpu, eval.num_rollouts=32, eval.limit_scenes=2, eval.export=true,
            eval.submission.account_name=rehearsal@example.com, "eval.submission.authors=[arma rehearsal]",
            eval.submission.affiliation=none, eval.submission.method_link=https://example.com]
  intent: [trainer=ddp_cpu, eval.limit_scenes=2]
