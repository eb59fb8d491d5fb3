# Default dataset: Waymo-like scenes generated with the SUMO traffic simulator.
source: sumo
name: sumo

# Each split: `networks` generated road networks (never shared between splits),
# each simulated `sims_per_network` times with different demand seeds.
splits:
  train: {networks: 12, sims_per_network: 2}
  val: {networks: 3, sims_per_network: 1}
  test: {networks: 3, sims_per_network: 1}

network:
  kinds: [grid, rand]          # alternated over a split's networks
  lanes: [1, 3]                # lanes per direction, drawn per network
  random_lanes_prob: 0.5       # chance that lane counts vary per edge in [1, lanes]
  grid_junctions: [3, 5]       # junctions per side of a grid
  grid_length: [120, 220]      # m between grid junctions
  rand_iterations: [25, 50]    # netgenerate --rand.iterations
  rand_distance: [90, 220]     # m, min / max edge length of random networks
  junction_type: traffic_light # grid junctions; random networks guess signals by traffic volume
  tls_guess_threshold: 40      # netgenerate --tls.guess.threshold (random networks)
  turnarounds: true

demand:
  vehicle_period: 0.5          # mean s between vehicle departures (Poisson)
  pedestrian_period: 2.0       # mean s between pedestrian departures
  uturn_fraction: 0.06         # share of car trips routed through a turnaround
  # Sizes in m; weight = share of vehicle departures.
  vehicle_types:
    - {id: car_compact, vclass: passenger, length: 4.2, width: 1.75, height: 1.45, weight: 0.30}
    - {id: car_sedan, vclass: passenger, length: 4.8, width: 1.85, height: 1.45, weight: 0.30}
    - {id: car_suv, vclass: passenger, length: 5.0, width: 2.0, height: 1.75, weight: 0.17}
    - {id: van, vclass: delivery, length: 6.0, width: 2.1, height: 2.4, weight: 0.06}
    - {id: truck, vclass: truck, length: 9.5, width: 2.5, height: 3.5, weight: 0.05}
    - {id: bus, vclass: bus, length: 12.0, width: 2.55, height: 3.2, weight: 0.03}
    - {id: bicycle, vclass: bicycle, length: 1.8, width: 0.65, height: 1.7, weight: 0.09}
  pedestrian: {length: 0.5, width: 0.6, height: 1.75}

sim:
  duration: 420.0              # s simulated per job
  step_length: 0.1             # s, must equal the WOMD frame interval
  lateral_resolution: 0.8      # m, sublane model: lane changes are continuous lateral motions

window:
  warmup: 90.0                 # s before the first window (network fills up)
  stride: 3.0                  # s between window starts
  egos_per_window: 3           # scenes per window (one ego each)
  max_ego_repeats: 2           # times one vehicle may be the ego of a scene
  agent_radius: 60.0           # m, agents whose track comes this close to the ego's current position
  max_agents: 64               # nearest first
  map_radius: 80.0             # m around the ego's route
  num_predict: 8               # tracks to predict: ego + nearest valid at the current frame

map:
  resample_spacing: 1.0        # m between polyline points
