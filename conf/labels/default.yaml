# Frame-level meta-action labeler (paper App. C). Mirrors arma.labels.config.LabelConfig.
# Frames are 0.1 s; every *_frames value counts frames.

# Half-width n of the window W_t = [t-n, t+n] (cubic curvature fit, stationary means).
window_half: 5
# Stationary: mean speed < eps_v [m/s] or mean per-frame step < eps_s [m] over W_t. The two say the same at
# 10 Hz (eps_s = eps_v * 0.1 s; the paper's eps_s = 0.1 m is 1 m/s, so creeping cars counted as stopped).
eps_v: 0.3
eps_s: 0.03
# Keep lane: |curvature| < eps_kappa [1/m] is straight (no turn); a lane-change span settles
# when lateral motion stops or the agent is within eps_d [m] of a lane centre.
eps_kappa: 0.015
eps_d: 0.3
# Lane change: lateral displacement over the maneuver >= d_min [m].
d_min: 1.75
# Turn: a run of one curvature sign with peak |kappa| >= kappa_min [1/m] and heading change
# >= theta_min [deg] (paper: 15; SUMO "straight" junction connections bend up to ~30 deg).
kappa_min: 0.015
theta_min_deg: 35.0
# U-turn: peak |kappa| > kappa_max [1/m] and heading change in [180 - alpha, 180 + alpha] [deg]
# (paper: alpha 15; windows and stops in the turnaround cut U-turns short of 165 deg).
kappa_max: 0.25
alpha_deg: 45.0
# Curvature from the fitted heading rate / speed (heading) or from fitted x, y (position).
curvature_from: heading
# Curvature is only trusted above this speed [m/s] (slow frames neither start nor break a turn).
min_curvature_speed: 1.0
# Straight or opposite-sign stretches up to this many frames inside a turn are bridged.
turn_gap_frames: 3
# Runs of one curvature sign with at most this much straight travel [m] between them are one curved stretch
# (a junction lane made of two arcs is one turn).
turn_merge_gap_m: 10.0
# A stretch cut by the track's start / end is a U-turn after >= uturn_cut_min_deg [deg] when at its cut end a lane
# runs within uturn_lane_alpha_deg [deg] of the reverse of its other end's heading; lanes bound at both ends of an
# uncut stretch must be within uturn_lane_alpha_deg of opposite (paper's alpha, on exact lane directions).
uturn_cut_min_deg: 90.0
uturn_lane_alpha_deg: 15.0
# Lane-change span: lateral speed w.r.t. the lane >= lc_lat_speed [m/s], at most lc_max_half_frames
# on each side of the lane-binding switch; the two lanes are >= lc_min_lane_gap [m] apart,
# and at most lc_max_lane_angle_deg [deg] apart in heading.
lc_lat_speed: 0.15
lc_max_half_frames: 40
lc_min_lane_gap: 2.0
lc_max_lane_angle_deg: 30.0
# A maneuver cut by the track's start or end needs only this fraction of d_min.
lc_cut_shift_fraction: 0.5
# Flicker suppression: runs shorter than this merge into a neighbour.
min_duration_frames: 5

matching:
  # Lane polylines are resampled every `spacing` [m] into a KD-tree; `k` nearest points are queried.
  spacing: 2.0
  k: 12
  # Candidates farther than max_distance [m] or off by more than max_heading_deg [deg] are dropped.
  max_distance: 4.0
  max_heading_deg: 60.0
  # Lane candidates kept per frame (the Viterbi states, plus one "no lane" state).
  max_candidates: 5
  # Emission cost (d / sigma_d)^2 + (dtheta / sigma_heading)^2, sigma in [m] and [deg].
  sigma_d: 1.0
  sigma_heading_deg: 20.0
  # Cost of the "no lane" state per frame, and of entering / leaving it.
  off_lane_cost: 16.0
  off_lane_switch_cost: 4.0
  # Transition costs between consecutive frames' lanes, by their relation in the lane graph.
  cost_successor: 0.5
  cost_neighbour: 4.0
  cost_successor2: 1.5
  cost_diagonal: 5.0
  cost_sibling: 6.0
  cost_predecessor: 8.0
  cost_jump: 12.0
  # Lane types vehicles may bind to (MapType codes; 3 = bike lane is left out).
  lane_types: [0, 1, 2]

long_interval:
  # Frames [start, end] (inclusive) of the fixed future interval: the 8 s future by default.
  start: 11
  end: 90
  # first_maneuver | majority
  rule: first_maneuver
  # Stationary when more than this share of the interval's judged frames are stationary.
  stationary_fraction: 0.5

validation:
  # Ground-truth stationary: speed below this [m/s].
  gt_stationary_speed: 0.3
  # Turn classes of junction passages: angle (by the visible heading change, below), or by SUMO's connection code
  # with partial turns ('L', 'R') as ignore | turn | keep_lane.
  gt_partial_turn: angle
  # angle: a passage turning >= the second value [deg] is a turn, below the first keep lane, "don't care" between
  # (SUMO codes 28-44 deg connections straight and partial turn alike).
  gt_turn_deg: [30.0, 45.0]
  # angle: a turnaround is a U-turn when at least this much [deg] of it is visible, else "don't care".
  gt_uturn_min_deg: 90.0
  # angle: any passage reversing the heading by at least this [deg] is a U-turn (paper's alpha = 15 deg off 180),
  # whatever SUMO's code (it codes a connection onto an antiparallel edge that is not the road's reverse 'l').
  gt_reversal_deg: 165.0
  # Lane-change events without a maneuver span get +-this many frames around the switch.
  gt_lc_event_half_frames: 15
  # GT maneuver events shorter than this that touch a track's first / last frame are "don't care".
  gt_min_boundary_frames: 10
  # Turn / U-turn events the agent does not finish (moving on) inside its track are "don't care".
  gt_ignore_unfinished_turns: true
  # Pieces of a SUMO lane-change span that hold no lane switch (a turn passage or a "don't care" frame cut them off the part that does:
  # the lateral drift on through a junction) are "don't care", not lane changes of their own.
  gt_ignore_lc_pieces: true
  # A predicted event matches a GT event of its class when they share >= min_overlap frames.
  min_overlap_frames: 1
  # Stationary frames inside a run of one maneuver class do not split the event.
  bridge_stationary: true
