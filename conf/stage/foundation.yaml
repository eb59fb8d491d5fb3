# Foundation model: CE(Â, A) over valid (agent, frame) pairs (paper §4.1).
name: foundation
_target_: arma.training.stages.foundation.FoundationStage
optimizer:
  _target_: pytorch_optimizer.Adan
  _partial_: true
  lr: 1.0e-2                   # paper: fixed, no decay
  betas: [0.98, 0.92, 0.99]
  weight_decay: 0.02
scheduler: null                # e.g. {_target_: torch.optim.lr_scheduler.CosineAnnealingLR, _partial_: true, T_max: 1000}
scheduler_interval: step       # step | epoch
init: null                     # {ckpt: <path>, new: [prefixes]} starts from another run's weights (not a resume)
freeze: []                     # submodules kept fixed and in eval mode
