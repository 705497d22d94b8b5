# For `impedance_cell bench --graph`: one free-motion trial, then two contact trials, 4 s circles.
name: bench
seed: 1
circle: {period: 4.0}
phases:
  - {kind: free_motion, trials: 1, min_trials: 1}
  - {kind: contact, trials: 2}
