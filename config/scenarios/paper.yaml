# The paper's experiment (section 5): free-motion learning until converged (at least 3 trials), then 10
# contact trials with PCN/VCN frozen, then crank estimation and 10 crank trials.
name: paper
seed: 1
phases:
  - {kind: free_motion, trials: 8, min_trials: 3}
  - {kind: contact, trials: 10}
  - {kind: crank, trials: 10, estimation_trials: 5}
