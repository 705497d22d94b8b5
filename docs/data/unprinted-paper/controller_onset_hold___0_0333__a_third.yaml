name: paper
seed: 1
dt: 0.001
urdf: arm.urdf
q_guess:
- 1.2
- 0.6
- 0.6
- 0.6
model_error:
  mass_scale: 1.2
  friction_known: false
circle:
  center:
  - -0.1
  - 0.0
  radius: 0.1
  start_angle: 0.0
  period: 8.0
surface:
  y_surface: -0.09
  x_switch: -0.1
  K_lin: 10000.0
  B_lin: 20.0
  M_lin: 0.1
  K_nl: 1000000.0
  B_nl: 2000.0
  M_nl: 0.1
surface_model:
  K:
  - 0.0
  - 10000.0
  B:
  - 0.0
  - 20.0
  M:
  - 0.0
  - 0.1
  clamp: true
crank:
  center:
  - 0.2
  - 0.0
  radius: 0.2
  inertia: 0.133
  damping: 0.5
  phi0_deg: 225.0
  K_grasp:
  - 10000.0
  - 10000.0
  B_grasp:
  - 20.0
  - 20.0
crank_varied:
  center: 0.0
  radius: 0.0
  inertia: 1.0
  damping: 1.0
  start_angle: 0.0
  seed: 0
crank_model:
  inertia: 0.066
  damping: 0.0
  K_c:
  - 0.0
  - 10000.0
  B_c:
  - 0.0
  - 20.0
  diagonal: true
  adapt_all: false
  bound: 4.0
  one_step: true
estimation:
  v0: 0.15
  v1: 0.15
  gamma: 0.7
  min_angle: 0.8
  given: false
  refine: true
controller:
  F_d:
  - 0.0
  - 5.0
  push_force:
  - 5.0
  - -5.0
  push_filter: 0.1
  brake_damping: 30.0
  null_stiffness: 2.0
  null_damping: 1.0
  crank_null_stiffness: 2.0
  onset_hold: 0.03333333333333333
  carry_virtual_trajectory: false
  ilc_window: 0.05
  contact_threshold: 0.05
  force_loop_gate: true
  modify_stiff_axes_only: true
  sensitivity_with_ein: true
rates:
  eta_p: 13000.0
  eta_v: 15.0
  eta_f_max: 0.0001
  eta_d_max: 0.01
  eta_e: 0.001
  p: 10.0
  eta_f_max_crank: 0.005
  eta_d_max_crank: 0.01
  eta_e_crank: 0.0001
  eta_kc: 100.0
  eta_bc: 50.0
learner:
  fresh_fcn_for_crank: true
networks:
  pv_output_gain: 100.0
  f_output_gain: 1.0
  ein_output_gain: 20.0
  ein_crank_output_gain: 0.005
  hidden_gain: 1.0
  pv_input_scale: 1.0
  f_input_scale: 1.0
  ein_input_scale: 1.0
  init_range: 0.01
schedule:
  batch: 1
  delay: 1
  env_batch: 1
  env_delay: 1
program:
  crank_period: 8.0
  approach_time: 2.0
  hold_time: 1.5
  max_push_time: 5.0
  brake_time: 1.0
  handle_error: 0.0
  baseline_stop: 0.3
varied_start:
  start_angle: 0.0
  posture: 0.0
  surface_height: 0.0
  seed: 0
  transfer_time: 2.0
phases:
- kind: free_motion
  trials: 8
  min_trials: 3
  converge_ratio: 0.9
  estimation_trials: 5
- kind: contact
  trials: 10
  min_trials: 1
  converge_ratio: 0.9
  estimation_trials: 5
- kind: crank
  trials: 10
  min_trials: 1
  converge_ratio: 0.9
  estimation_trials: 5
