# Foundation model: CE(Â, A) over valid (agent, frame) pairs (paper §4.1).
name: foundation
_target_: arma.training.stages.foundation.FoundationStage
optimizer:
  _target_: pytorch_optimizer.Adan
  _partial_: true
  lr: 1.0e-2                   # paper: fixed, no decay
  betas: [0.98, 0.92, 0.99]
  weight_decay: 0.02
