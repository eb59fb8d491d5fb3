# Waymo Sim Agents realism metrics (paper §5.3, Table 3) of num_rollouts closed-loop rollouts per scene.
# A foundation checkpoint runs without meta-actions; a controllable one samples them (ego and others).
name: realism
split: val
limit_scenes: null         # scenes spread evenly over the split (null = all); e.g. 32 for the CPU profile
num_rollouts: 32           # the challenge's 32
num_steps: 80              # the challenge's 8 s
batch_size: 1
ego: sampled               # meta-action source: sampled / log / foundation
others: sampled
config: "2025"             # "2024" or "2025" challenge config (bins, weights, traffic-light metric)
official_quirks: true      # false: the corrected variants of the official code's deviations (README)
export: false              # true: also write submission/arma.binproto-*-of-* and submission/submission.tar.gz
submission:                # the method's metadata (required fields when export=true; see README)
  account_name: ""
  unique_method_name: arma
  authors: []
  affiliation: ""
  description: "ARMA: autoregressive meta-actions (arma reproduction)"
  method_link: ""
  acknowledge_complies_with_closed_loop_requirement: true
sampling:
  temperature: 1.0
  top_k: 0
  top_p: 1.0
  guidance: 0.0            # meta-action guidance w: token logits l + w (l - l_keep_lane); 0 = none
