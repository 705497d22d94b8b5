# Parameters of the environment-identification node (/env_id).
env_id:
  ros__parameters:
    scenario: smoke
