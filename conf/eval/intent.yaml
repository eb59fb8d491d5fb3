# Intent interpretation (paper App. E.1): teacher-forced meta-action accuracy / per-class F1 / confusion on the
# split, and on the benchmark's lane-change and turn scenes the rate of rollouts returning to keep lane within
# return_window frames after the labeler sees the injected maneuver end.
name: intent
split: val
list: ${paths.root_dir}/lists/decision-${data.name}-${eval.split}-v2.json
limit_scenes: null         # per part: split scenes and listed maneuver scenes (null = all)
num_rollouts: 10
num_steps: 80
batch_size: 1
inject_frames: 1
others: foundation
return_window: 30          # 3 s
sampling:
  temperature: 1.0
  top_k: 0
  top_p: 1.0
  guidance: 0.0            # meta-action guidance w: token logits l + w (l - l_keep_lane); 0 = none
