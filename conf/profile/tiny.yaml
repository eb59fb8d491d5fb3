# Seconds per run: the chain's tests (data=sumo_tiny, a D = 16 model, 2 training steps, 2 scenes per evaluation).
name: tiny
data: sumo_tiny
prepare: [data=sumo_tiny]
train: [experiment=tiny, trainer.limit_train_batches=2, trainer.limit_val_batches=1, loader.limit_scenes.val=2,
        "callbacks.rich_progress_bar=null"]
shared: [foundation]     # trained once (seed 0); every seed's staged run starts from it
variant_train:
  regression: [model.future_frames=80]
evaluate:
  decision: [eval.limit_scenes=2, eval.num_rollouts=2, eval.num_steps=20]
  realism: [eval.limit_scenes=1, eval.num_rollouts=2]
  intent: [eval.limit_scenes=2]
