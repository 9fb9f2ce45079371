# Navigation map on random scenes (issue 9): trial i draws its own scene of 6 disks from a
# dedicated child of its seed, the same scene for every controller. `make maps` runs it as a
# grid of measurement-noise family (x) x measurement-bound scale 1, 2, 3 (y):
#   smfbench map configs/map_random.yaml --out results/map_random \
#     --x noise.measurement.type=gaussian,uniform,mixed,bias,drift,adversarial \
#     --y "noise.measurement.bound=[0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2],[0.3,0.3,0.15,0.3]"
# Everything else is the paper's navigation setting (configs/mixed.yaml).
name: map_random
seed: 2026
trials: 100
noise:
  process: {type: uniform, bound: [0.01, 0.01, 0.005, 0.02], outlier_prob: 0.0}   # bounded: the cells differ in the measurement only
  measurement: {type: mixed, bound: [0.10, 0.10, 0.05, 0.10], outlier_prob: 0.05, outlier_scale: [3.0, 5.0]}
scene:
  start: [0.0, 0.0, 0.7853981633974483, 0.0]
  goal: [10.0, 10.0]
  goal_tolerance: 0.3
  workspace: [[-1.0, 11.0], [-1.0, 11.0]]
  vehicle_radius: 0.3
  safety_margin: 0.2
  max_time_s: 40.0
  generator:
    kind: random_disks
    count: 6
    radius: [0.3, 0.7]
    area: [[1.0, 9.0], [1.0, 9.0]]   # obstacle centres: between start and goal
    min_gap: 0.5                     # edge to edge between any two obstacles, m
    free_margin: 0.2                 # start/goal clearance beyond radius + vehicle + margin, m
    placement: fixed                 # start and goal as above
    max_draws: 200
mpc: {horizon: 20, control_horizon: 10, sqp_iterations: 1, solver: sqp, qp_solver: osqp}
controllers: [smf_mpc, ukf_mpc, r_mpc, smf_zono_mpc, smf_tube_mpc, smf_tube_mpc_safe]   # issue 33: the zonotopic SMF and its tube beside the paper's three
