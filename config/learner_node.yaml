# Parameters of the learner node (/learner).
learner:
  ros__parameters:
    scenario: smoke
