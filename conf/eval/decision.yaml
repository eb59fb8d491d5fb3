# Decision following (paper §5.2, App. D): inject each listed scene's target into the ego at the current frame,
# sample num_rollouts futures (other agents on the foundation), judge each with the labeler.
name: decision
split: val
list: ${paths.root_dir}/lists/decision-${data.name}-${eval.split}-v2.json   # eval=decision_list builds it
limit_scenes: null         # listed scenes spread evenly over the list (null = all); e.g. 40 for the CPU profile
num_rollouts: 10           # N samples per scene (the paper's 10)
num_steps: 80              # 8 s
batch_size: 1              # scenes per rollout batch (seeds depend on the batch's scenes: keep 1 to compare runs)
inject_frames: 1           # the target is forced at the current frame only, then the model's own meta-actions
protocol: paper            # paper (inject_frames, then the model's own) | hold (the target forced over the horizon)
no_injection: true         # also sample every scene with no injection, same seeds: the injection gain
inject_counterfactuals: true  # also inject the list's counterfactual targets (maneuvers the log does not do)
others: foundation         # the other agents: no meta-actions
viewer_scenes: []          # scenario ids of listed scenes whose samples get viewers/<id>.html (HTML viewer)
sampling:
  temperature: 1.0
  top_k: 0
  top_p: 1.0
  guidance: 0.0            # meta-action guidance w: token logits l + w (l - l_keep_lane); 0 = none
