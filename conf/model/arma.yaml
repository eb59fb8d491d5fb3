# Model sizes (paper App. D.3: D = 64, environment fusion x3, three temporal layers).
d_model: 64
num_heads: 4
position_head_ratio: 0.5       # heads rotated by 2D position; the others by heading (DRoPE)
num_env_layers: 3
num_time_layers: 3
num_meta_layers: 3
d_a: null                      # filled from the token vocabulary (tokens.vocab n_acc * n_yaw)
d_c: null                      # filled from the meta-action classes (8, arma.labels.MetaAction)
hist_ma: true                  # meta-action predictor sees the shifted past meta-actions
map_points: ${preprocess.map.num_points}
map_attr_dim: 2
map_subgraph_layers: 2
ffn_mult: 4
agent_feature_frequencies: 8   # sin/cos octaves of each agent feature beside it (0 = raw features, as experiment=paper)
prev_token: true               # embed the previous frame's control token (read off the states); experiment=paper: false
prev_token_lags: 8             # with prev_token: embed the tokens of the last L frames (one table each; 1 = the previous only)
leader_features: true          # the nearest agent ahead (gap, closing speed, its acceleration) as agent features; experiment=paper: false
acc_bins: null                 # filled from the token vocabulary (tokens.vocab acceleration bin centres)
yaw_bins: null                 # filled from the token vocabulary (tokens.vocab yaw-rate bin centres)
dropout: 0.0                   # CPU default (1.2-1.3x faster, same 20-min curve); experiment=paper: 0.1
rope_position_base: 100.0
rope_time_base: 100.0
dt: ${tokens.dt}
max_frames: 91
env_frame_chunk: 8
map_neighbors: 32             # agent→map reads the 32 nearest map tokens per agent and frame (0 = all, as the paper)
kind: arma                     # arma (AR) | regression (stage=regression)
