# The committed reference bag (test/data/reference/): the smoke scenario shortened so that its bag stays
# under 5 MB (a 3 s circle, two free-motion and two contact trials, two crank estimates, one crank trial).
name: reference
seed: 1
circle: {period: 3.0}
program: {crank_period: 3.0}
phases:
  - {kind: free_motion, trials: 2, min_trials: 2}
  - {kind: contact, trials: 2}
  - {kind: crank, trials: 1, estimation_trials: 2}
