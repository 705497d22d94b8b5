# Task 2, the crank (section 5.2), after free-motion learning.
name: crank
seed: 1
phases:
  - {kind: free_motion, trials: 8, min_trials: 3}
  - {kind: crank, trials: 10, estimation_trials: 5}
