# make demo: a small SUMO dataset in a minute or two (2 + 1 + 1 networks, 3-minute simulations).
defaults:
  - sumo

name: sumo_demo
splits:
  train: {networks: 2, sims_per_network: 1}
  val: {networks: 1, sims_per_network: 1}
  test: {networks: 1, sims_per_network: 1}
sim:
  duration: 180.0
