# Robustness of the multi-controller (issue 10): random rest-to-rest paths through the Type 2 locus,
# controller model error +-15 %, sensor and drive noise, command delay 0-2 periods, eps 0.05-0.2.
#   fivebar sweep fivebar_control/fivebar_control/studies/robustness.yaml --report sweeps/robustness/report
name: robustness
runs: 1000
seed: 2026
base: paper                  # the paper's gains, controller and plant; its waypoints are replaced
set:
  segment_duration_s: 0.4
  hold_s: 0.3
sample:
  epsilon: {dist: uniform, low: 0.05, high: 0.2}
  model_error.mass_scale: {dist: uniform, low: 0.85, high: 1.15}
  model_error.inertia_scale: {dist: uniform, low: 0.85, high: 1.15}
  model_error.friction_scale: {dist: uniform, low: 0.85, high: 1.15}
  plant.sensors.joint_position_noise_std_rad: {dist: uniform, low: 0.0, high: 2.0e-5}    # ~0-3 encoder counts
  plant.sensors.joint_velocity_noise_std_rad_s: {dist: uniform, low: 0.0, high: 2.0e-3}
  plant.actuators.torque_noise_std_Nm: {dist: uniform, low: 0.0, high: 0.01}
  pipeline_periods: {dist: choice, values: [1, 2, 3]}     # command delay d - 1 = 0, 1, 2 periods
random_path:
  waypoints: 3               # 3 rest points, 2 segments, each crossing the locus
  min_segment_m: 0.03
report:
  maps:
    - [epsilon, model_error.mass_scale]
    - [pipeline_periods, plant.sensors.joint_position_noise_std_rad]
