# Training cache built by prepare.py after the scenes (tokens, labels, agent selection, map inputs).
enabled: true
max_agents: 64          # trained / simulated agents per scene, nearest to the ego first
batch_scenes: 16        # scenes tokenised together (vectorised inference)
map:
  num_points: 10        # points per map token, in the token's local frame
  segment_length: 20.0  # m, polylines are cut into pieces at most this long
  max_tokens: 512       # nearest to the ego first
