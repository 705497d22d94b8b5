# Parameters of the recorder node (/recorder). The orchestrator sets output to the run's directory.
recorder:
  ros__parameters:
    diagnostics_period: 1.0
    flush_period: 0.5
    take_period: 0.005
