# Task 1, free motion only (section 5.1.1).
name: free_motion
seed: 1
phases:
  - {kind: free_motion, trials: 8, min_trials: 3}
