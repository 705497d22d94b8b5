# Seconds of wall time, for tests: a faster circle (4 s per revolution), two free-motion trials, three
# contact trials, crank estimation (4 estimates) and two crank trials of 4 s.
name: smoke
seed: 1
circle: {period: 4.0}
program: {crank_period: 4.0}
phases:
  - {kind: free_motion, trials: 2, min_trials: 2}
  - {kind: contact, trials: 3}
  - {kind: crank, trials: 2, estimation_trials: 4}
