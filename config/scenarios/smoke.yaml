# Seconds long, for tests: a short circle (2 s per revolution), two free-motion trials, two contact trials,
# crank estimation and two crank trials of 2 s.
name: smoke
seed: 1
circle: {period: 2.0}
crank: {period: 2.0}
phases:
  - {kind: free_motion, trials: 2, min_trials: 2}
  - {kind: contact, trials: 2}
  - {kind: crank, trials: 2, estimation_trials: 3}
