# A handful of scenes in seconds (tests and smoke runs).
defaults:
  - sumo

name: sumo_tiny
splits:
  train: {networks: 1, sims_per_network: 1}
  val: {networks: 1, sims_per_network: 1}
  test: {networks: 1, sims_per_network: 1}
network:
  kinds: [grid]
  grid_junctions: [3, 3]
  grid_length: [120, 150]
sim:
  duration: 60.0
window:
  warmup: 30.0
  stride: 5.0
  egos_per_window: 2
