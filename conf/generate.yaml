# python generate.py ckpt=<run>/checkpoints/last.ckpt [scene=val/3] \
#   ['inject=[{agent: ego, frame: 10, action: left_lane_change, frames: 40}]'] [num_rollouts=8] [data=sumo_tiny]
# Writes rollouts.npz and rollouts.png to ${paths.log_dir}/generate/runs/<time> (hydra.run.dir=... to choose),
# with viewer=true also viewer.html.
# data / tokens / labels / preprocess pick the preprocessing cache as in train.yaml, so the same overrides work.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: sumo
  - tokens: ctra
  - labels: default
  - preprocess: default

task_name: generate
# A checkpoint of train.py (any stage): <run>/checkpoints/last.ckpt or best-*.ckpt.
ckpt: ???
# <split>/<index> (order of the split's cache) or <split>/<scenario_id>.
scene: val/0
# Meta-actions forced on agents: [{agent, frame, action, frames}, ...]; agent = ego, a row of the sample's agents
# (0 = ego) or 'id:<agent id>'; action = a name (keep_lane, left_lane_change, turn_left, ...) or its code;
# in force over frames [frame, frame + frames), frame in the generated future [current, current + num_steps).
inject: []
num_rollouts: 8
num_steps: 80              # generated frames after the current one
# Meta-action source of agents outside an injection: sampled (from the predictor), log (labels of the logged
# future) or foundation (none). A foundation checkpoint runs every agent as foundation and refuses injections.
ego: sampled
others: foundation
seed: 0
# true: also write viewer.html, one self-contained page (no server, no network) to step through the rollouts frame
# by frame, with the judge's verdict on the ego per sample; with injections it shows them next to the same rollouts
# without the injections (same seed), which it saves as rollouts_sampled.npz.
viewer: false
# true with injections: also the same seeds without them (rollouts_sampled.npz), drawn side by side with the
# injected run as rollouts_compare.png, each panel titled with how many samples perform the injected class.
compare: false
sampling:
  temperature: 1.0         # 0 = greedy
  top_k: 0                 # 0 = all classes
  top_p: 1.0               # 1 = no nucleus cut
  guidance: 0.0            # meta-action guidance w: token logits l + w (l - l_keep_lane); 0 = none
speed:
  compile: false           # true: compiled rotary kernels (pays ~20-40 s of compiling; worth it for long rollouts)
device: cpu                # cpu, cuda, cuda:1, ...
