# The paper's experiment (section 5) with a harder crank: the true grasp between handle and end-effector
# differs from the given K_c = diag(0, 1e4) N/m, B_c = diag(0, 20) N s/m in both axes (tangential, radial:
# 8e3 and 1.5e4 N/m, 30 and 15 N s/m), on top of the paper's I_c and B_phi errors. `paper`'s true grasp is
# the given radial one in both axes (docs/method.md).
name: crank_grasp
seed: 1
crank: {K_grasp: [8000.0, 15000.0], B_grasp: [30.0, 15.0]}
phases:
  - {kind: free_motion, trials: 8, min_trials: 3}
  - {kind: contact, trials: 10}
  - {kind: crank, trials: 10, estimation_trials: 5}
