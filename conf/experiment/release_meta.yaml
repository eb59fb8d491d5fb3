# @package _global_
# The released staged meta model (release/meta.ckpt, HistMA on): stage=meta on the released foundation, the same
# 3 852 train scenes, 3 000 steps at the constant Adan lr, validation on 128 val scenes every 250 steps with the
# teacher-forced control signal (val/control/*). Beyond the paper's staged stage, what made the model read the
# meta-action at equal steps (benchmarks/meta_control.py, docs/training.md): only the environment encoder frozen
# (T_env still read from the cache; the temporal layers and head train with the injector), the action loss of the
# frames near maneuver starts weighed 5x, and maneuver labels moved up to 30 frames before their start in training
# (10 held an injected turn only 6-15 frames in closed loop, 30 holds it 44-50: CHANGELOG, Measurements).
# After release/foundation.ckpt exists:
#   python train.py experiment=release_meta hydra.run.dir=outputs/release/meta
defaults:
  - override /stage: meta
foundation_ckpt: ${paths.root_dir}/release/foundation.ckpt
data:
  splits:
    train:
      sims_per_network: 1
loader:
  batch_size: 4
  limit_scenes: {train: null, val: 128, test: null}
stage:
  env_cache: true
  freeze: [foundation.agent_encoder, foundation.map_encoder, foundation.fusion]
  onset_weight: 5.0
  onset_advance: 30
trainer:
  max_epochs: null
  max_steps: 3000
  check_val_every_n_epoch: null
  val_check_interval: 250
  log_every_n_steps: 25
callbacks:
  rich_progress_bar: null
  step_checkpoint:
    every_n_train_steps: 25
