# make demo: the short chain a new user runs first (a small SUMO dataset, a short foundation + meta training,
# one decision evaluation). Illustrative only: a few steps of training learn little.
name: demo
data: sumo_demo
prepare: [data=sumo_demo]
train: [trainer.max_epochs=1, trainer.max_steps=8, loader.batch_size=4, loader.limit_scenes.train=32,
        loader.limit_scenes.val=8, speed.compile=false]
variant_train: {}
evaluate:
  decision: [eval.limit_scenes=5, eval.num_rollouts=4, eval.num_steps=40]
  realism: [eval.limit_scenes=2, eval.num_rollouts=4]
  intent: [eval.limit_scenes=10]
