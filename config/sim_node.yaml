# Parameters of the simulator node (/sim), each at its declared default:
#   ros2 run impedance_learning sim_node --ros-args --params-file config/sim_node.yaml
# Written from impedance_learning/ros/parameters.py (change a default there) by
#   python -m impedance_learning.ros.reference --write
sim:
  ros__parameters:
    # scenario name (config/scenarios/NAME.yaml) or YAML path: every node of one cell must read the same
    #   one (read-only)
    scenario: smoke
    # stepping: lockstep waits for each command; realtime steps at wall-clock pace (one of lockstep,
    #   realtime; read-only)
    mode: lockstep
    # environment in contact with the end-effector (the controller sets it between two steps) (one of
    #   free, surface, crank)
    environment: free
    # the surface moved up (+) or down from the scenario's height [m] (the controller's program sets it
    #   between trials of a varied start) (range [-0.1, 0.1])
    surface_offset: 0.0
    # start stepping at once; if false, wait for ~/start (read-only)
    autostart: true
    # real-time mode: a command older than this triggers a safe stop [s] (range [0.001, 10]; read-only)
    command_timeout: 0.05
    # joint damping of the safe stop [N m s/rad] (range [0, 100])
    safe_stop_damping: 2.0
    # x_min, x_max, y_min, y_max [m]: an end point outside trips the latched safe stop (cleared by
    #   ~/reset) (read-only)
    workspace: [-0.35, 0.55, -0.35, 0.35]
    # a joint faster than this [rad/s] trips the latched safe stop (divergence) (range [0.1, 1000];
    #   read-only)
    max_joint_velocity: 10.0
    # lockstep: re-publish an unanswered state after this wall time [s] (range [0.01, 60])
    republish_period: 1.0
    # lockstep: a state unanswered for this wall time is reported as a missing command (ERROR in
    #   /diagnostics, command_timeouts); the simulator keeps waiting [s] (range [0.1, 3600])
    lockstep_timeout: 5.0
    # wall-clock period of /diagnostics [s] (range [0.05, 60])
    diagnostics_period: 1.0
    # publish /ee_pose every this many steps (10: 100 Hz at dt = 1 ms) (range [1, 10000])
    pose_period: 10
    # publish /cell/markers every this many steps (100: 10 Hz at dt = 1 ms) (range [1, 100000])
    marker_period: 100
    # run this process's Fast DDS threads (dds.*) under SCHED_BATCH: an arriving sample does not preempt
    #   the step loop, which takes what arrived at its next wake-up; false: the policy the process
    #   started with (read-only)
    dds_sched_batch: true
    # SCHED_FIFO priority (1-99) of the step loop's thread and of this process's Fast DDS threads, as
    #   ros2_control's thread_priority; 0: the default policy (then dds_sched_batch applies). Needs
    #   root, CAP_SYS_NICE or ulimit -r; without it a WARN and the default policy. impedance_cell run
    #   --realtime gives the controller 50 and the simulator 51 (range [0, 99]; read-only)
    loop_priority: 0
