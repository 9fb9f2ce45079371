# Safety-liveness frontier on random scenes (issue 20): the scene family of map_random, the
# measurement bound at twice the default, every controller at every margin scale on the same
# paired trials. `make frontier-random` runs it:
#   smfbench frontier configs/frontier_random.yaml --out results/frontier_random \
#     --scale 0.5,0.75,1,1.5,2,3 --x noise.measurement.type=gaussian,uniform,mixed,bias,drift,adversarial
# Even trial indices tune the scale at each collision budget, odd ones report it (docs/frontier.md).
name: frontier_random
seed: 2026
trials: 100
noise:
  process: {type: uniform, bound: [0.01, 0.01, 0.005, 0.02], outlier_prob: 0.0}
  measurement: {type: mixed, bound: [0.20, 0.20, 0.10, 0.20], outlier_prob: 0.05, outlier_scale: [3.0, 5.0]}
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
    area: [[1.0, 9.0], [1.0, 9.0]]
    min_gap: 0.5
    free_margin: 0.2
    placement: fixed
    max_draws: 200
mpc: {horizon: 20, control_horizon: 10, sqp_iterations: 1, solver: sqp, qp_solver: osqp}
controllers: [smf_mpc, smf_zono_mpc, ukf_mpc, ukf_mpc_gated, r_mpc, smf_mpc_safe, smf_zono_mpc_safe, ukf_mpc_safe]
