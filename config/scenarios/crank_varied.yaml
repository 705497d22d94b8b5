# Any reasonable crank (section 5.2 with another crank per seed): free-motion learning, then crank
# estimation and 10 crank trials on a crank drawn for the seed about the paper's: centre within +-3 cm,
# radius 0.15-0.25 m, inertia and friction from half to twice the paper's (0.133 kg m^2, 0.5 N m s/rad),
# the handle's start angle within +-30 deg. The controller's given model stays the paper's (I-hat_c 0.066,
# B-hat_phi 0, K_c diag(0, 1e4), B_c diag(0, 20)).
name: crank_varied
seed: 1
crank_varied: {center: 0.03, radius: 0.05, inertia: 2.0, damping: 2.0, start_angle: 30.0}
phases:
  - {kind: free_motion, trials: 8, min_trials: 3}
  - {kind: crank, trials: 10, estimation_trials: 5}
