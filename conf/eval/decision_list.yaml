# Mine the benchmark list from a split (labeler rules; SUMO ground truth confirms). Deterministic.
name: decision_list
split: val
list: ${paths.root_dir}/lists/decision-${data.name}-${eval.split}-v2.json
max_per_class: 150
onset:                     # a lane-change / turn target counts only when its maneuver starts after the current frame
  onset_margin_s: 0.5      # neither the labeler nor the simulator shows it up to this long after the current frame
  max_lane_offset_m: 0.5   # and the ego drives along its lane then: |lateral offset| to the centerline
  max_lane_heading_deg: 5.0  # and |heading - lane direction|
counterfactual:            # the other classes the map allows from the ego's lane (injected as counterfactuals)
  min_lane_change_m: 30.0  # a same-direction neighbour beside at least this much of the lane ahead
  turn_deg: 45.0           # a lane turning between these (deg) within reach along the exits is a turn
  u_turn_deg: 135.0
  straight_deg: 20.0       # keep lane: straight lanes (at most this turn) continue the lane over the reach
  horizon_s: 8.0           # reach: the current speed over this long
  min_reach_m: 20.0        # at least this far
