# Parameters of the controller node (/controller).
controller:
  ros__parameters:
    scenario: smoke
    schedule_batch: 1
    schedule_delay: 1
    publish_period: 10
    dds_sched_batch: true
    loop_priority: 0  # SCHED_FIFO priority of the step loop (impedance_cell run --realtime sets 50)
