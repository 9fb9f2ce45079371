# Predictive safety filter map (issue 19, docs/safety.md): the scenes, noise and seed of
# configs/map_random.yaml (trial i pairs with map_random's trial i), the controllers with and
# without the safety filter. `make map-safety` runs it as a grid of measurement-noise family (x)
# x measurement-bound scale 1, 2, 3 (y): the bounded families (uniform, bias, drift,
# adversarial), where the certificate is a proof, and mixed noise, outside the guarantee:
#   smfbench map configs/map_safety.yaml --out results/map_safety \
#     --x noise.measurement.type=uniform,bias,drift,adversarial,mixed \
#     --y "noise.measurement.bound=[0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2],[0.3,0.3,0.15,0.3]"
name: map_safety
seed: 2026
trials: 100
noise:
  process: {type: uniform, bound: [0.01, 0.01, 0.005, 0.02], outlier_prob: 0.0}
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
    area: [[1.0, 9.0], [1.0, 9.0]]
    min_gap: 0.5
    free_margin: 0.2
    placement: fixed
    max_draws: 200
mpc: {horizon: 20, control_horizon: 10, sqp_iterations: 1, solver: sqp, qp_solver: osqp}
safety:              # the documented defaults (smfbench/config/schema.py SafetyParams, docs/safety.md)
  rest_steps: 1      # steps at rest certified after the backup's nominal stop (docs/safety.md: 0, 1, 5 measured)
  max_backup_steps: 60
  margin_m: 0.0      # clearance demanded beyond vehicle + obstacle radius, m
  order: 4.0         # zonotope order kept in the propagation (generators per dimension)
  kappa_sigma: 3.0   # ukf_mpc_safe / r_mpc_safe: the k-sigma box certified (a heuristic)
  choice: widest     # the override: the certified candidate with the widest slack, the hold near rest (brake: braking only)
  reverse_speed: 0.5 # the candidates' nominal speed floor is -0.5 m/s (reversing away)
  hold_range_m: 0.5  # the hold backs away from an obstacle or edge nearer than this (beyond the vehicle radius)
  hold_retreat: 0.1  # ... every state of the set at 0.1 m/s or more
  hold_backup: target  # the hold's backups end at its target speed
  uncertified: widest  # with no candidate certified: the one whose tube is least violated
controllers: [smf_zono_mpc, smf_zono_mpc_safe, smf_mpc, smf_mpc_safe, ukf_mpc, ukf_mpc_safe, r_mpc, r_mpc_safe]
