# Staged fine-tuning (paper §4.2-4.3, the default): load a foundation checkpoint strictly, freeze it (eval mode,
# no dropout), train the meta-action predictor and injector with CE(Ĉ, C) + λ·CE(Â, A).
# foundation_ckpt=<path> picks the checkpoint; without it the newest finished stage=foundation run under
# ${paths.log_dir}/train on the same data with the same model sizes is used.
defaults:
  - foundation
  - _self_
name: meta
_target_: arma.training.stages.meta.MetaStage
action_loss_weight: 1.0        # λ
onset_weight: 1.0              # action-loss weight of the frames within ±1 s of a maneuver's start (1: the paper's
                               # plain CE; the other frames weigh 1)
onset_advance: 0               # training only: each agent's maneuvers labelled from up to this many frames before
                               # their start (over keep lane), as after an injection (0: the labels as they are)
contrast_weight: 0.0           # training only: weight of the contrast loss near maneuver starts (the logged token
                               # likelier under the agent's meta-action than under keep lane; 0: none)
closed_loop_every: 0           # training only: every this many steps (from step 0) a closed-loop batch: the model's
                               # own CAT-K rollout with the logged meta-actions injected, trained on its states with
                               # recovery targets (arma.training.closed_loop; 0: teacher forcing only)
closed_loop_top_k: 5           # CAT-K: each rollout step takes the model's top-k token nearest the recovery control
closed_loop_lookahead: 20      # frames the recovery's correction is held over to reach the log again (2 s)
init:
  ckpt: ${foundation_ckpt}
  required: true               # stop at once, printing the command that trains a foundation, if none is found
  new: [predictor., injector.] # tensors the foundation checkpoint does not have
freeze: [foundation]
env_cache: false               # true: T_env of every sample computed once (the foundation is frozen) and read from disk
                               # (<split cache>/env-<weights digest>/, ~0.5 MB a sample; 2.1x faster steps on 2 cores)
