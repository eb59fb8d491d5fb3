# @package _global_
# The released SUMO foundation (release/foundation.ckpt): the CPU defaults' model trained long on every scene of
# the first simulation of each train network (3 852 scenes, what `make paper` prepares), constant Adan lr 1e-2 for
# three quarters of the run, then a cosine decay to a tenth (warm-up / stable / decay). Counted in optimizer steps,
# so the run is the same on any machine; validation on 128 val scenes every 250 steps draws the learning curve.
# From nothing: python prepare.py data=sumo data.splits.train.sims_per_network=1 '~data.splits.test'
#               python train.py experiment=release_foundation hydra.run.dir=outputs/release/foundation
# Resume (a later session, from the committed state): add ckpt_path=release/resume/foundation-last.ckpt
data:
  splits:
    train:
      sims_per_network: 1
loader:
  batch_size: 4
  limit_scenes: {train: null, val: 128, test: null}
stage:
  scheduler:
    _target_: arma.training.schedules.warmup_cosine
    _partial_: true
    total_steps: null          # trainer.max_steps
    warmup_steps: 0
    hold_ratio: 0.75
    final_ratio: 0.1
  scheduler_interval: step
trainer:
  max_epochs: null
  max_steps: 8000
  check_val_every_n_epoch: null
  val_check_interval: 250
  log_every_n_steps: 25
callbacks:
  rich_progress_bar: null
  step_checkpoint:
    every_n_train_steps: 25
