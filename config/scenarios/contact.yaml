# Task 1 with the contact surface (section 5.1.2), after free-motion learning.
name: contact
seed: 1
phases:
  - {kind: free_motion, trials: 8, min_trials: 3}
  - {kind: contact, trials: 10}
