# make paper: every table on the default SUMO data on 2 CPU cores (README, "Reproducing the tables").
# Training length is counted in optimizer steps (32 per epoch of the 256 train scenes at the profile's batch 8,
# sized before train.py's defaults moved to batch 4 and 1 728 scenes; the profile pins the 256 scenes its sizes
# were measured on), not timed, so a run is the same run on any machine; the README gives the measured seconds
# per step behind the sizes.
# The fine-tuned variants validate on 32 val scenes (a 128-scene validation costs ~70 s, a fifth of such a run);
# the foundation validates on 128 after epochs 3 and 6 (its last, whose val accuracy is the quality gate).
# CPU-profile deviations (named in the README and the tables' captions):
# - one foundation (seed 0) for every seed: the seed axis varies the fine-tuning and the evaluation's sampling;
# - the from-scratch variants (joint, joint_nohist, long_interval) start from this profile's foundation weights
#   and train every parameter jointly (stage.init), since training each from scratch as long as the foundation
#   does not fit the budget; the regression baseline has no foundation-shaped decoder and trains from scratch.
# - the data is the default SUMO dataset's val split and the first simulation of each of its 12 train networks
#   (the first 12 of the 24 train shards; training reads 256 scenes spread over them), no test split: the
#   profile's runs never read more, and `make data` later adds the rest to the same folders.
name: cpu
data: sumo
prepare: [data=sumo, data.splits.train.sims_per_network=1, "~data.splits.test"]
train: [trainer.max_epochs=1000, "callbacks.rich_progress_bar=null", loader.batch_size=8,
        data.splits.train.sims_per_network=1, loader.limit_scenes.train=256]
needs: {joint: foundation, joint_nohist: foundation, long_interval: foundation}
shared: [foundation]
variant_train:
  foundation: [trainer.max_steps=192, trainer.check_val_every_n_epoch=3]
  meta: [trainer.max_steps=32, loader.limit_scenes.val=32]
  meta_nohist: [trainer.max_steps=32, loader.limit_scenes.val=32]
  joint: [trainer.max_steps=32, loader.limit_scenes.val=32, "stage.init={ckpt: '\\${foundation_ckpt}', new: [predictor., injector.]}"]
  joint_nohist: [trainer.max_steps=32, loader.limit_scenes.val=32, "stage.init={ckpt: '\\${foundation_ckpt}', new: [predictor., injector.]}"]
  long_interval: [trainer.max_steps=32, loader.limit_scenes.val=32, "stage.init={ckpt: '\\${foundation_ckpt}', new: [predictor., injector.]}"]
  regression: [trainer.max_steps=64, loader.limit_scenes.val=32]
evaluate:
  decision: [eval.limit_scenes=25]
  realism: [eval.limit_scenes=8, eval.num_rollouts=8]
  intent: [eval.limit_scenes=25]
