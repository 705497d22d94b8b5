# Parameters of the simulator node (/sim). Structural ones are read-only; see the README's table.
sim:
  ros__parameters:
    mode: lockstep
    environment: free
    command_timeout: 0.05
    safe_stop_damping: 2.0
    republish_period: 1.0
    diagnostics_period: 1.0
    dds_sched_batch: true
    loop_priority: 0  # SCHED_FIFO priority of the step loop (impedance_cell run --realtime sets 50)
